"""Shared fixtures: one smoke-profile run of the first three stages, reused by many tests."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_pipeline_script(stage: str, *overrides: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run pipelines/<stage>.py as a Hydra app (profile smoke unless overridden) in `cwd`."""
    args = [sys.executable, str(ROOT / "pipelines" / f"{stage}.py"), "profile=smoke",
            f"hydra.run.dir={cwd}/hydra", *overrides]
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=600, check=False)


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory) -> Path:
    """data/ and reports/ of simulate -> inject -> stack -> augment -> folds on the smoke profile."""
    work = tmp_path_factory.mktemp("smoke")
    for stage in ("simulate", "inject", "stack", "augment", "folds"):
        extra = ["augment=all"] if stage == "augment" else []  # every map, though smoke trains two
        done = run_pipeline_script(stage, "simulate.workers=2", "paths.data=data", "paths.reports=reports", *extra,
                                   cwd=work)
        assert done.returncode == 0, f"{stage} failed:\n{done.stdout}\n{done.stderr}"
    return work
