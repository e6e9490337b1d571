"""The MLflow model registry entry of the best pruned net: an MLflow pyfunc that carries the
project's own model file (widths + metadata + state dict) and classifies raw 15 x 31 SDIs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mlflow
import numpy as np
from mlflow.pyfunc import PythonModel, PythonModelContext

from aerofdc.data.sdi import N_COLUMNS, N_ROWS
from aerofdc.io import sha256_file
from aerofdc.nets.evaluate import predict
from aerofdc.nets.modelfile import load_model_file

FILE_TAG = "model_sha256"  # a version's model file, so a rerun of the same net reuses it


class FdcPyfunc(PythonModel):
    """predict(SDIs [N, 15, 31] or [N, 465]) -> class probabilities [N, 10]."""

    def load_context(self, context: PythonModelContext) -> None:
        self.net, self.meta = load_model_file(context.artifacts["model_file"])

    # MLflow reads these hints: an ndarray input turns its schema inference and input checks
    # off, as no hints did
    def predict(
        self,
        context: PythonModelContext,
        model_input: np.ndarray,
        params: dict[str, Any] | None = None,
    ) -> np.ndarray:
        sdi = np.asarray(model_input, dtype=np.float32).reshape(-1, N_ROWS, N_COLUMNS)
        return predict(self.net, self.meta, sdi)


def register(model_file: Path, name: str, alias: str) -> str:
    """Point `alias` of registered model `name` at `model_file`: the version that already holds
    this file (a rerun of the same net), or a new version logged as a pyfunc in the active run."""
    client = mlflow.MlflowClient()
    digest = sha256_file(model_file)
    same = [
        v
        for v in client.search_model_versions(f"name = '{name}'")
        if v.tags.get(FILE_TAG) == digest
    ]
    if same:
        version = str(max(int(v.version) for v in same))
    else:
        info = mlflow.pyfunc.log_model(
            name="model",
            python_model=FdcPyfunc(),
            artifacts={"model_file": str(model_file)},
            registered_model_name=name,
            pip_requirements=["torch", "torchvision", "numpy", "mlflow"],
        )
        version = str(info.registered_model_version)
        client.set_model_version_tag(name, version, FILE_TAG, digest)
    client.set_registered_model_alias(name, alias, version)
    return version
