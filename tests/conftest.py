"""Shared fixtures: one `dvc repro` of the smoke profile, and runs of stage scripts built on its
data, reused by many tests."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import yaml
from postgres import free_port

ROOT = Path(__file__).resolve().parents[1]
AEROFDC = Path(sys.executable).with_name("aerofdc")  # the console script pyproject installs
# Session fixtures that run the smoke pipeline's stages: a test that uses one is `slow`, as is
# one marked so that runs the pipeline itself (`make test-fast` leaves those out; `make test`
# runs everything). Each is built once per session, by whichever xdist worker asks first
# (`built_once`); EVALUATED_FIXTURES are written to by the tests that read them (models
# registered into their MLflow store), so those tests share one worker.
PIPELINE_FIXTURES = {"smoke_run", "smoke_trained", "evaluated", "swept", "dvc_repo"}
EVALUATED_FIXTURES = {"evaluated", "swept"}
LEAD = "pipeline"  # the group that starts the build of the pipeline fixtures


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook reads the groups into the node ids
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark the tests of PIPELINE_FIXTURES slow, and group and order the tests for pytest-xdist
    (`make test` runs `-n 2 --dist loadgroup --no-loadscope-reorder`, which hands the groups out
    in this order): each module's tests in a group of their own, so that its module fixtures are
    built once; the tests of EVALUATED_FIXTURES in one group, LEAD, first, so that one worker
    starts building the smoke pipeline (14 minutes here) while the other runs the tests that
    need none; the other modules of the pipeline fixtures last, by then built."""
    for item in items:
        if PIPELINE_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)
        item.add_marker(pytest.mark.xdist_group(_group(item)[1]))
    items.sort(key=lambda item: _group(item)[0])  # stable: files in their order within


def _group(item: pytest.Item) -> tuple[int, str]:
    """The rank of a test's xdist group in the order they are handed out, and the group."""
    module = item.nodeid.partition("::")[0]
    fixtures = set(getattr(item, "fixturenames", ()))
    if EVALUATED_FIXTURES & fixtures:
        return 0, LEAD
    if PIPELINE_FIXTURES & fixtures:
        return 2, f"pipeline {module}"
    return 1, module


def built_once(tmp_path_factory, name: str, build: Callable[[Path], None]) -> Path:
    """The folder `name` after `build(folder)`, run once per test session: the first xdist
    worker to ask builds it while another that asks waits on a lock, then both read it (a test
    that reruns, sweeps or commits works on a copy). Under plain pytest, the session's own."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # the workers' parent
    folder, built, failed = root / name, root / f"{name}.built", root / f"{name}.failed"
    with (root / f"{name}.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released as the file closes
        if failed.exists():
            pytest.fail(f"{name}, built by another worker, failed:\n{failed.read_text()}")
        if not built.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            try:
                build(folder)
            except BaseException as error:
                failed.write_text(str(error))
                raise
            built.touch()
    return folder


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


@pytest.fixture(autouse=True)
def _no_store_leaks_into_the_next_test() -> Iterator[None]:
    """`mlflow.set_tracking_uri` in a test exports MLFLOW_TRACKING_URI, which a later test's
    tracking.setup in the same worker would take for the user's store."""
    from aerofdc import tracking

    environment, exported = os.environ.get("MLFLOW_TRACKING_URI"), tracking._exported
    yield
    if environment is None:
        os.environ.pop("MLFLOW_TRACKING_URI", None)
    else:
        os.environ["MLFLOW_TRACKING_URI"] = environment
    tracking._exported = exported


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

    def build(work: Path) -> None:
        for name in UPSTREAM_DATA:
            shutil.copytree(dvc_repo / "data" / name, work / "data" / name)
        shutil.copytree(dvc_repo / "reports" / "flights", work / "reports" / "flights")
        done = run_pipeline_script(
            "augment", "augment=all", "paths.data=data", "paths.reports=reports", cwd=work
        )
        assert done.returncode == 0, f"augment failed:\n{done.stdout}\n{done.stderr}"

    return built_once(tmp_path_factory, "smoke", build)


@pytest.fixture(scope="session")
def smoke_trained(dvc_repo, smoke_run, tmp_path_factory) -> Path:
    """A copy of `smoke_run` after finetune (both smoke methods, folds 0-1) and compare:
    `dvc_repo`'s outputs of those stages, and its MLflow store with only their runs (training is
    deterministic, tests/reliability/test_determinism.py, so training again would write the same
    nets, at minutes of the suite's critical path)."""

    def build(work: Path) -> None:
        shutil.copytree(smoke_run / "data", work / "data")
        shutil.copytree(dvc_repo / "models" / "finetune", work / "models" / "finetune")
        compare = yaml.safe_load((dvc_repo / "dvc.yaml").read_text())["stages"]["compare"]
        for out in (next(iter(o)) if isinstance(o, dict) else o for o in compare["outs"]):
            copy = shutil.copytree if (dvc_repo / out).is_dir() else shutil.copy
            (work / out).parent.mkdir(parents=True, exist_ok=True)
            copy(dvc_repo / out, work / out)
        shutil.copy(dvc_repo / "mlflow.db", work / "mlflow.db")
        _keep_only_runs_of(work / "mlflow.db", {"finetune", "compare"})

    return built_once(tmp_path_factory, "trained", build)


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

    def build(work: Path) -> None:
        copy_run(smoke_trained, work)
        for stage, extra in (("prune", ["prune.ratio=0.5"]), ("evaluate", [])):
            done = run_pipeline_script(stage, *extra, cwd=work)
            assert done.returncode == 0, done.stdout + done.stderr

    return built_once(tmp_path_factory, "evaluate", build)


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

    def build(work: Path) -> None:
        # .gitignore too: as in the project, DVC then writes no .gitignore into data/ or models/
        # (one there would change the hash of a directory a later stage depends on in a clone)
        project = (
            "dvc.yaml",
            "conf",
            "src",
            "pipelines",
            ".dvc/config",
            ".dvcignore",
            ".gitignore",
        )
        for item in project:
            target = work / item
            target.parent.mkdir(parents=True, exist_ok=True)
            (shutil.copytree if (ROOT / item).is_dir() else shutil.copy)(ROOT / item, target)
        (work / "params.yaml").write_text(params_yaml("smoke"))
        subprocess.run(["git", "init", "-q"], cwd=work, check=True)
        first = dvc(work, "repro", extra_env={RECORD_READS: str(work / "reads")})
        (work / "first_repro.log").write_text(first)

    return built_once(tmp_path_factory, "repo", build)


# the sweep `swept` runs: finetune's folds 0 and 1 (one epoch) in parallel, and a bad fold
SWEEP = ["hydra/launcher=parallel", "augment=all_tile", "train.epochs=1", "cv.fold=0,1,7"]


@pytest.fixture(scope="session")
def swept(evaluated, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """A copy of `evaluated` after a Hydra multirun (SWEEP) into the same MLflow store, and
    the multirun's result (it exits 2: one member fails)."""

    def build(work: Path) -> None:
        copy_run(evaluated, work)
        done = run_pipeline_script(
            "finetune", *SWEEP, f"hydra.sweep.dir={work / 'multirun'}", cwd=work, multirun=True
        )
        (work / "sweep.pickle").write_bytes(pickle.dumps(done))

    work = built_once(tmp_path_factory, "swept", build)
    return work, pickle.loads((work / "sweep.pickle").read_bytes())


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
