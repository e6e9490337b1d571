"""Shared fixtures: one `dvc repro` of the smoke profile, and runs of stage scripts built on its
data, reused by many tests."""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from postgres import free_port

ROOT = Path(__file__).resolve().parents[1]
AEROFDC = Path(sys.executable).with_name("aerofdc")  # the console script pyproject installs
# Session fixtures that run the smoke pipeline's stages: a test that uses one is `slow`, as is
# one marked so that runs the pipeline itself (`make test-fast` leaves those out; `make test`
# runs everything).
PIPELINE_FIXTURES = {"smoke_run", "smoke_trained", "evaluated", "swept", "dvc_repo"}


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook reads the groups into the node ids
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark the tests of PIPELINE_FIXTURES slow, and group the tests for pytest-xdist (`make
    test` runs `-n 2 --dist loadgroup`): those of PIPELINE_FIXTURES in one group, so that one
    worker builds the fixtures once while the others run the rest, each module's other tests in
    a group of their own, so that its module fixtures are built once too."""
    for item in items:
        group = item.nodeid.partition("::")[0]
        if PIPELINE_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)
            group = "pipeline"
        item.add_marker(pytest.mark.xdist_group(group))


def missing_tool(reason: str) -> None:
    """Skip the calling test (or module), saying why, for want of a tool `.ci/run` installs
    (Chromium, PostgreSQL, playwright); with CI=true fail instead: CI must run every test."""
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI=true, but {reason}", pytrace=False)
    pytest.skip(reason, allow_module_level=True)


@pytest.fixture(scope="session")
def postgres():
    """A PostgreSQL server of this session (tests/postgres.py); skipped, saying why, on a
    machine without Debian's `postgresql` package (`.ci/run` installs it; CI=true: failed)."""
    from postgres import Postgres, missing

    if reason := missing():
        missing_tool(reason)
    server = Postgres().start()
    yield server
    server.stop()


def stage_env() -> dict[str, str]:
    """The environment for stage subprocesses: `mlflow.set_tracking_uri` in a test exports
    MLFLOW_TRACKING_URI, which would send every later stage's runs to that test's store."""
    return {
        k: v
        for k, v in os.environ.items()
        if k not in ("MLFLOW_TRACKING_URI", "MLFLOW_REGISTRY_URI")
    }


def run_pipeline_script(
    stage: str,
    *overrides: str,
    cwd: Path,
    multirun: bool = False,
    env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess:
    """Run pipelines/<stage>.py as a Hydra app (profile smoke unless overridden) in `cwd`, with
    `env` added to stage_env()."""
    args = [
        sys.executable,
        str(ROOT / "pipelines" / f"{stage}.py"),
        *(["-m"] if multirun else []),
        "profile=smoke",
        f"hydra.run.dir={cwd}/hydra",
        *overrides,
    ]
    return subprocess.run(
        args,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        env={**stage_env(), **(env or {})},
    )


# what simulate -> inject -> stack -> augment -> folds write under data/ (dvc.yaml's outs)
UPSTREAM_DATA = ("flights", "injected", "sdi", "augment", "folds")


@pytest.fixture(scope="session")
def smoke_run(dvc_repo, tmp_path_factory) -> Path:
    """data/ of simulate -> inject -> stack -> augment -> folds (smoke profile) and the flight
    and index map figures: `dvc_repo`'s, with every index map built (augment=all; the smoke
    profile trains two)."""
    work = tmp_path_factory.mktemp("smoke")
    for name in UPSTREAM_DATA:
        shutil.copytree(dvc_repo / "data" / name, work / "data" / name)
    shutil.copytree(dvc_repo / "reports" / "flights", work / "reports" / "flights")
    done = run_pipeline_script(
        "augment", "augment=all", "paths.data=data", "paths.reports=reports", cwd=work
    )
    assert done.returncode == 0, f"augment failed:\n{done.stdout}\n{done.stderr}"
    return work


@pytest.fixture(scope="session")
def smoke_trained(dvc_repo, smoke_run, tmp_path_factory) -> Path:
    """A copy of `smoke_run` after finetune (both smoke methods, folds 0-1) and compare:
    `dvc_repo`'s outputs of those stages, and its MLflow store with only their runs (training is
    deterministic, tests/reliability/test_determinism.py, so training again would write the same
    nets, at minutes of the suite's critical path)."""
    work = tmp_path_factory.mktemp("trained")
    shutil.copytree(smoke_run / "data", work / "data")
    shutil.copytree(dvc_repo / "models" / "finetune", work / "models" / "finetune")
    compare = yaml.safe_load((dvc_repo / "dvc.yaml").read_text())["stages"]["compare"]
    for out in (next(iter(o)) if isinstance(o, dict) else o for o in compare["outs"]):
        copy = shutil.copytree if (dvc_repo / out).is_dir() else shutil.copy
        (work / out).parent.mkdir(parents=True, exist_ok=True)
        copy(dvc_repo / out, work / out)
    shutil.copy(dvc_repo / "mlflow.db", work / "mlflow.db")
    _keep_only_runs_of(work / "mlflow.db", {"finetune", "compare"})
    return work


def _keep_only_runs_of(store: Path, stages: set[str]) -> None:
    """Delete the runs of the MLflow store at `store` whose stage is not in `stages`, and its
    registered models, as if only those stages had run."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{store}")
    for experiment in client.search_experiments():
        for run in client.search_runs([experiment.experiment_id]):
            if run.data.tags.get("stage") not in stages:
                client.delete_run(run.info.run_id)
    for model in client.search_registered_models():
        client.delete_registered_model(model.name)


@pytest.fixture(scope="session")
def evaluated(smoke_trained, tmp_path_factory) -> Path:
    """A copy of `smoke_trained` after prune (a fixed ratio, all four criteria) and evaluate."""
    work = copy_run(smoke_trained, tmp_path_factory.mktemp("evaluate"))
    for stage, extra in (("prune", ["prune.ratio=0.5"]), ("evaluate", [])):
        done = run_pipeline_script(stage, *extra, cwd=work)
        assert done.returncode == 0, done.stdout + done.stderr
    return work


def dvc(work: Path, *args: str, extra_env: dict[str, str] | None = None) -> str:
    """`dvc ARGS` in `work`; it must succeed. Stages call `python`: the one running the tests,
    as under `uv run`."""
    env = {**stage_env(), "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    env.update(extra_env or {})
    done = subprocess.run(
        [sys.executable, "-m", "dvc", *args],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=3600,  # a whole smoke pipeline on a busy 2-core machine
        env=env,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


@pytest.fixture(scope="session")
def dvc_repo(tmp_path_factory) -> Path:
    """A git + DVC copy of the project on the smoke profile after one `dvc repro` of every
    stage, each stage recording the settings it read into reads/ (config.RECORD_READS). The
    smoke pipeline of the whole session: tests read it, and one that reruns, sweeps or commits
    works on a copy (`copy_repo`)."""
    from aerofdc.config import RECORD_READS, params_yaml

    work = tmp_path_factory.mktemp("dvc") / "repo"
    work.mkdir()
    # .gitignore too: as in the project, DVC then writes no .gitignore into data/ or models/
    # (one there would change the hash of a directory a later stage depends on in a clone)
    project = ("dvc.yaml", "conf", "src", "pipelines", ".dvc/config", ".dvcignore", ".gitignore")
    for item in project:
        target = work / item
        target.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree if (ROOT / item).is_dir() else shutil.copy)(ROOT / item, target)
    (work / "params.yaml").write_text(params_yaml("smoke"))
    subprocess.run(["git", "init", "-q"], cwd=work, check=True)
    first = dvc(work, "repro", extra_env={RECORD_READS: str(work / "reads")})
    (work / "first_repro.log").write_text(first)
    return work


# the sweep `swept` runs: finetune's folds 0 and 1 (one epoch) in parallel, and a bad fold
SWEEP = ["hydra/launcher=parallel", "augment=all_tile", "train.epochs=1", "cv.fold=0,1,7"]


@pytest.fixture(scope="session")
def swept(evaluated, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """A copy of `evaluated` after a Hydra multirun (SWEEP) into the same MLflow store, and
    the multirun's result (it exits 2: one member fails)."""
    work = copy_run(evaluated, tmp_path_factory.mktemp("swept"))
    done = run_pipeline_script(
        "finetune", *SWEEP, f"hydra.sweep.dir={work / 'multirun'}", cwd=work, multirun=True
    )
    return work, done


def copy_repo(source: Path, target: Path) -> Path:
    """A copy of the project in `source` (a git + DVC repository, its cache and stores) at
    `target`."""
    shutil.copytree(source, target, symlinks=True)
    return target


def tree_hashes(folder: Path) -> dict[str, str]:
    """sha256 of every file under `folder` (links followed), by relative path."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def copy_run(source: Path, target: Path) -> Path:
    """Copy a run's data/, models/, reports/ and MLflow store into `target`."""
    for name in ("data", "models", "reports"):
        if (source / name).exists():
            shutil.copytree(source / name, target / name)
    if (source / "mlflow.db").exists():
        shutil.copy(source / "mlflow.db", target / "mlflow.db")
    return target


def majority_rate_of(work: Path, fold: int, splitter: str = "random") -> float:
    """The accuracy of always answering the most frequent class on the test part of `fold`
    in the run in `work` (its data/sdi labels and data/folds table): what a net that answers
    one class scores at best."""
    import numpy as np
    import pandas as pd

    from aerofdc.data.faults import majority_rate
    from aerofdc.data.folds import windows

    labels = np.load(work / "data" / "sdi" / "labels.npy")
    table = pd.read_parquet(work / "data" / "folds" / "folds.parquet")
    return majority_rate(labels[windows(table, splitter, fold, "test")])


def mlflow_runs(work: Path, filter_string: str = "") -> list:
    """Runs of experiment aerofdc in `work`/mlflow.db, read by a client of that store alone
    (not mlflow's process-wide tracking URI, which other tests move)."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{work / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("aerofdc")
    return (
        client.search_runs([experiment.experiment_id], filter_string=filter_string)
        if experiment
        else []
    )


@contextlib.contextmanager
def mlflow_server(backend: str, log: Path, *options: str) -> Iterator[str]:
    """`mlflow server` over the store `backend` on a free 127.0.0.1 port while the block runs;
    its URL. Its output goes to `log`; without the GenAI job runner (seven huey consumer
    processes nothing here uses)."""
    port = free_port()
    with log.open("w") as out:
        server = subprocess.Popen(
            [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", backend]
            + f"--host 127.0.0.1 --port {port} --workers 1".split()
            + list(options),
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**stage_env(), "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"},
        )
        url = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 240  # a busy 2-core machine needs a minute or more
            while True:
                try:
                    with urllib.request.urlopen(f"{url}/health", timeout=5) as r:
                        if r.status == 200:
                            break
                except OSError:
                    pass
                assert server.poll() is None, log.read_text()
                assert time.monotonic() < deadline, "mlflow server: no /health within 240 s"
                time.sleep(1)
            yield url
        finally:
            with contextlib.suppress(ProcessLookupError):  # the server and its uvicorn worker
                os.killpg(server.pid, signal.SIGTERM)
                try:
                    server.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(server.pid, signal.SIGKILL)
            server.wait()
