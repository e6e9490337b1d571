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
from conftest import ROOT, mlflow_runs, stage_env

# The cheapest target with DVC metrics and every kind of plot (training curves, tuning trials,
# confusion matrices): evaluate, on one method x one fold x one criterion of the smoke profile
NARROW = ("profile=smoke", "augment=all_repeat", "cv.folds=[0]", "prune=l1")
# what the experiments need of the project: params.yaml as committed (the cpu profile's) and
# the committed ablation table, for its plot
PROJECT = (
    *("dvc.yaml", "params.yaml", "conf", "src", "pipelines", "reports/ablation.csv"),
    *(".dvc/config", ".dvc/.gitignore", ".dvcignore", ".gitignore"),
)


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
def project(tmp_path) -> Path:
    """A git repository of the project, one commit."""
    work = tmp_path / "repo"
    for item in PROJECT:
        target = work / item
        target.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree if (ROOT / item).is_dir() else shutil.copy)(ROOT / item, target)
    _run(work, "git", "init", "-q")
    _run(work, "git", "config", "user.email", "test@aerofdc")
    _run(work, "git", "config", "user.name", "test")
    _run(work, "git", "add", "-A")
    _run(work, "git", "commit", "-qm", "project")
    return work


@pytest.mark.slow  # the smoke pipeline through evaluate, then prune and evaluate again
def test_two_experiments_are_compared_by_metrics_and_plots(project):
    committed = (project / "params.yaml").read_text()

    _dvc(project, "exp", "run", "--temp", "-n", "base", *_set(*NARROW), "evaluate")
    assert (project / "params.yaml").read_text() == committed  # the workspace is untouched
    assert _run(project, "git", "status", "--porcelain") == ""
    longer = _set(*NARROW, "prune.epochs=2")
    _dvc(project, "exp", "run", "--queue", "-n", "longer", *longer, "evaluate")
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
    evaluated = mlflow_runs(project, "tags.stage = 'evaluate'")
    assert len(evaluated) >= 2
    mlruns = (project / "mlruns").resolve().as_uri()
    assert all(run.info.artifact_uri.startswith(mlruns) for run in evaluated)
    studies = optuna.get_all_study_summaries(f"sqlite:///{project / 'optuna.db'}")
    assert studies and all(s.n_trials >= 1 for s in studies)
