"""The MLflow model registry entry of the best pruned net: an MLflow pyfunc that carries the
project's own model file (widths + metadata + state dict) and classifies raw 15 x 31 SDIs."""

from __future__ import annotations

from pathlib import Path

import mlflow
import numpy as np

from aerofdc.evaluate import predict
from aerofdc.modelfile import load_model_file


class FdcPyfunc(mlflow.pyfunc.PythonModel):
    """predict(SDIs [N, 15, 31] or [N, 465]) -> class probabilities [N, 10]."""

    def load_context(self, context) -> None:
        self.net, self.meta = load_model_file(context.artifacts["model_file"])

    def predict(self, context, model_input, params=None):
        sdi = np.asarray(model_input, dtype=np.float32).reshape(-1, 15, 31)
        return predict(self.net, self.meta, sdi)


def register(model_file: Path, name: str, alias: str) -> str:
    """Log `model_file` as a pyfunc in the active run, register it as `name`, point `alias` at it."""
    info = mlflow.pyfunc.log_model(
        name="model", python_model=FdcPyfunc(), artifacts={"model_file": str(model_file)},
        registered_model_name=name, pip_requirements=["torch", "torchvision", "numpy", "mlflow"],
    )
    version = str(info.registered_model_version)
    mlflow.MlflowClient().set_registered_model_alias(name, alias, version)
    return version
