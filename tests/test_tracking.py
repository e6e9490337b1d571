"""Relative SQLite stores (MLflow's `sqlite:///mlflow.db`, Optuna's `sqlite:///optuna.db`) are
files of the project, also when DVC runs a stage in a temporary copy (`dvc exp run --temp` or
`--queue`: the stage's working directory is under .dvc/tmp/exps/, DVC_ROOT the project)."""

from __future__ import annotations

import os
from pathlib import Path

import mlflow
import pytest

from aerofdc import tracking


@pytest.fixture
def experiment_copy(tmp_path, monkeypatch) -> tuple[Path, Path]:
    """(project, copy): the working directory is a copy under the project's .dvc/tmp/exps, as
    DVC runs an experiment's stages, and DVC_ROOT names the project."""
    project = tmp_path / "project"
    copy = project / ".dvc" / "tmp" / "exps" / "standalone" / "tmpabc"
    copy.mkdir(parents=True)
    monkeypatch.chdir(copy)
    monkeypatch.setenv("DVC_ROOT", str(project))
    return project, copy


def test_relative_sqlite_stores_resolve_against_dvc_root(experiment_copy):
    project, _ = experiment_copy
    assert tracking.store_uri("sqlite:///mlflow.db") == f"sqlite:///{project.resolve()}/mlflow.db"
    assert tracking.store_uri("sqlite:///stores/optuna.db") == (
        f"sqlite:///{project.resolve()}/stores/optuna.db"
    )
    for unchanged in (
        "sqlite:////abs/mlflow.db",
        "sqlite:///:memory:",
        "postgresql://db.example/optuna",
        "http://127.0.0.1:5000",
    ):
        assert tracking.store_uri(unchanged) == unchanged


def test_without_dvc_a_relative_store_stays_in_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.delenv("DVC_ROOT", raising=False)
    monkeypatch.chdir(tmp_path)
    assert tracking.store_uri("sqlite:///mlflow.db") == f"sqlite:///{tmp_path.resolve()}/mlflow.db"


def test_mlflow_runs_and_artifacts_land_in_the_project_not_the_copy(experiment_copy):
    project, copy = experiment_copy
    saved, uri = dict(os.environ), mlflow.get_tracking_uri()  # set_tracking_uri exports it
    try:
        os.environ.pop("MLFLOW_TRACKING_URI", None)
        tracking.setup("sqlite:///mlflow.db", "aerofdc")
        with mlflow.start_run() as run:
            (copy / "note.txt").write_text("x")
            mlflow.log_artifact(str(copy / "note.txt"))
        artifacts = mlflow.get_run(run.info.run_id).info.artifact_uri
    finally:
        mlflow.set_tracking_uri(uri)
        os.environ.clear()
        os.environ.update(saved)
    assert (project / "mlflow.db").is_file() and not (copy / "mlflow.db").exists()
    assert artifacts.startswith((project.resolve() / "mlruns").as_uri())
    assert list((project / "mlruns").rglob("note.txt")) and not (copy / "mlruns").exists()


def test_a_second_setup_goes_to_its_own_store_unless_the_user_set_one(tmp_path, monkeypatch):
    # set_tracking_uri exports MLFLOW_TRACKING_URI: the first setup's store must not stick
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    saved = mlflow.get_tracking_uri()
    first, second, user = (f"sqlite:///{tmp_path / name}.db" for name in ("a", "b", "user"))
    try:
        for uri in (first, second):
            tracking.setup(uri, "aerofdc")
            assert mlflow.get_tracking_uri() == uri
        monkeypatch.setenv("MLFLOW_TRACKING_URI", user)
        for uri in (first, second):
            tracking.setup(uri, "aerofdc")
            assert mlflow.get_tracking_uri() == user
    finally:
        mlflow.set_tracking_uri(saved)
