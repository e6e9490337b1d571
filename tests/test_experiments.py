"""DVC experiments on the smoke profile: two variants composed by DVC's Hydra integration, one
in a temporary copy (`--temp`), one through the queue (`--queue`); then `dvc exp show`,
`dvc metrics diff` and `dvc plots diff` between them, and the stores they wrote."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
from conftest import ROOT, copy_repo, mlflow_runs, stage_env

# what the experiments need of the project besides the smoke pipeline `dvc_repo` ran:
# params.yaml as committed (the cpu profile's; each experiment composes its own) and the
# committed ablation table, for its plot
PROJECT = ("params.yaml", "reports/ablation.csv", ".dvc/.gitignore", ".gitignore")
# the base experiment is dvc_repo's smoke run (nothing reruns); the other prunes by l1 alone
# for 2 epochs, which reruns prune@l1 and evaluate: the cheapest change with DVC metrics and
# every kind of plot (training curves, tuning trials, confusion matrices)
BASE = ("profile=smoke",)
LONGER = (*BASE, "prune=l1", "prune.epochs=2")


def _run(work: Path, *args: str) -> str:
    # stages call `python`: the one running the tests, as under `uv run`
    env = {**stage_env(), "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    env.pop("DVC_ROOT", None)
    done = subprocess.run(
        list(args), cwd=work, capture_output=True, text=True, timeout=900, env=env, check=False
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def _dvc(work: Path, *args: str) -> str:
    return _run(work, sys.executable, "-m", "dvc", *args)


def _set(*overrides: str) -> list[str]:
    return [arg for item in overrides for arg in ("-S", item)]


@pytest.fixture
def project(dvc_repo, tmp_path) -> Path:
    """A copy of `dvc_repo` (the smoke profile, every stage run once) as one git commit."""
    work = copy_repo(dvc_repo, tmp_path / "repo")
    # its MLflow store names dvc_repo's mlruns/ (absolute): the experiments start one of their own
    (work / "mlflow.db").unlink()
    shutil.rmtree(work / "mlruns", ignore_errors=True)
    for item in PROJECT:
        shutil.copy(ROOT / item, work / item)
    _run(work, "git", "config", "user.email", "test@aerofdc")
    _run(work, "git", "config", "user.name", "test")
    _run(work, "git", "add", "-A")
    _run(work, "git", "commit", "-qm", "project")
    return work


@pytest.mark.slow  # prune@l1 and evaluate again on the smoke pipeline
def test_two_experiments_are_compared_by_metrics_and_plots(project):
    committed = (project / "params.yaml").read_text()

    base = _dvc(project, "exp", "run", "--temp", "-n", "base", *_set(*BASE), "evaluate")
    assert "Running stage" not in base, base  # the smoke run, as dvc_repo left it
    assert (project / "params.yaml").read_text() == committed  # the workspace is untouched
    assert _run(project, "git", "status", "--porcelain") == ""
    _dvc(project, "exp", "run", "--queue", "-n", "longer", *_set(*LONGER), "evaluate")
    _dvc(project, "exp", "run", "--run-all")  # a queue worker runs it; this waits for it

    shown = _dvc(project, "exp", "show", "--csv")
    assert "base" in shown and "longer" in shown
    for name in ("best_criterion", "l1.accuracy", "unpruned.macro_f1", "prune.epochs", "profile"):
        assert name in shown, shown
    # --all: the smoke nets' accuracies may not differ (latencies always do)
    metrics = _dvc(project, "metrics", "diff", "--all", "base", "longer")
    assert "reports/metrics.json" in metrics and "l1.accuracy" in metrics, metrics

    plots = json.loads(_dvc(project, "plots", "diff", "base", "longer", "--json"))
    assert not plots.get("errors"), plots["errors"]
    for plot in (
        "reports/curves/all_repeat_fold0.csv",
        "reports/prune/l1_tuning.csv",
        "reports/prune/pareto.csv",
        "reports/predictions/unpruned.csv",
        "reports/predictions/l1.csv",
        "reports/ablation.csv",
    ):
        (rendered,) = plots["data"][plot]
        assert rendered["revisions"] == ["base", "longer"], (plot, rendered["revisions"])
        if "predictions" in plot:  # DVC's confusion template over class names
            assert '"actual": "no fault"' in json.dumps(rendered["content"])

    # Both ran in copies under .dvc/tmp/exps/ (deleted since); their relative stores
    # (sqlite:///mlflow.db, sqlite:///optuna.db) are the project's
    assert not list((project / ".dvc" / "tmp" / "exps").glob("**/mlflow.db"))
    evaluated = mlflow_runs(project, "tags.stage = 'evaluate'")  # the stage's and its nets'
    stage_runs = [r for r in evaluated if "mlflow.parentRunId" not in r.data.tags]
    assert len(stage_runs) == 1  # the longer experiment's (the base reran nothing)
    mlruns = (project / "mlruns").resolve().as_uri()
    assert all(run.info.artifact_uri.startswith(mlruns) for run in evaluated)
    studies = optuna.get_all_study_summaries(f"sqlite:///{project / 'optuna.db'}")
    assert studies and all(s.n_trials >= 1 for s in studies)
