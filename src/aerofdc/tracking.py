"""MLflow tracking: one experiment, a parent run per stage invocation, nested runs below it.

The tracking URI defaults to a SQLite file in the project (`sqlite:///mlflow.db`): MLflow's
file store raises on MLflow >= 3.13. `MLFLOW_TRACKING_URI` in the environment wins over the
config, so a shared tracking server (PostgreSQL backend) needs no config change.

A Hydra multirun is one more level (aerofdc.stages.sweep): a parent run `sweep <stage> ...`,
and one member run per job, named and tagged by the job's overrides; the stage logs into its
member run instead of opening its own parent run.

A relative SQLite store (`sqlite:///mlflow.db`, and Optuna's `sqlite:///optuna.db`) is a file
of the project, wherever a stage runs: `dvc exp run --temp` and `--queue` run the stages in a
copy under .dvc/tmp/exps/, which DVC deletes afterwards, and pass the project's own root in
DVC_ROOT (measured with DVC 3.67). `store_uri` is the one place such a URI is resolved, and
`tracking_uri` the one place the environment's is chosen over the config's; `aerofdc ui` (`make ui`)
serves that store.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import mlflow

from aerofdc.config import Tracking, load_params
from aerofdc.errors import ConfigError
from aerofdc.io import process_alive
from aerofdc.killpoints import reached

ROOT = Path(__file__).resolve().parents[2]


def git_commit() -> str:
    try:
        done = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=False
        )
    except OSError:
        return "unknown"
    return done.stdout.strip() or "unknown"


# MLflow 3 records what an experiment is for; one of unknown kind is taken for GenAI. The 3.18
# UI's own GenAI / Model training switch (kept by the browser) still wins over it, so the links
# this project prints carry UI_QUERY.
EXPERIMENT_KIND = "custom_model_development"
UI_QUERY = "?workflowType=machine_learning"
MEMBER_TAG = "sweep_member"  # on a sweep's member runs, which a stage logs into
# on every run a stage opens: the machine and process, so that a rerun of the stage can tell a
# run whose process was killed (fail_dead_runs) from one still running
HOST_TAG, PID_TAG = "aerofdc.host", "aerofdc.pid"


def _owner() -> dict[str, str]:
    return {HOST_TAG: socket.gethostname(), PID_TAG: str(os.getpid())}


_hosting: set[str] = set()  # member runs a stage run already logs into (a second one nests)


SQLITE = "sqlite:///"


def project_root() -> Path:
    """The directory relative stores live in: the project DVC runs the stage for (DVC_ROOT, set
    by DVC for every stage; under `dvc exp run --temp`/`--queue` the project the experiment came
    from, not the temporary copy the stage runs in), else the working directory."""
    return Path(os.environ.get("DVC_ROOT") or ".")


def store_uri(uri: str) -> str:
    """`uri` with a relative SQLite file resolved against `project_root()`
    (`sqlite:///mlflow.db` -> `sqlite:////<project>/mlflow.db`); other URIs unchanged."""
    path = uri.removeprefix(SQLITE)
    if path == uri or not path or path.startswith(("/", ":memory:")):
        return uri
    return SQLITE + str(project_root().resolve() / path)


def configured_tracking(params: Path = Path("params.yaml")) -> Tracking:
    """The tracking section of `params` (the pipeline's params.yaml), or the schema's default
    where there is no such file (a model used outside the project)."""
    return load_params(params).tracking if params.is_file() else Tracking()


# set_tracking_uri exports the store as MLFLOW_TRACKING_URI (for subprocesses): the store setup
# last chose, and whether it was the user's MLFLOW_TRACKING_URI, so that a later setup in the same
# process (tests, `make ablate`) still tells the user's variable from this process's own export
_exported: tuple[str | None, bool] = (None, False)


def _user_uri() -> str | None:
    environment = os.environ.get("MLFLOW_TRACKING_URI")
    exported, from_user = _exported
    return environment if environment and (environment != exported or from_user) else None


def tracking_uri(configured: str) -> str:
    """The store runs go to: the user's MLFLOW_TRACKING_URI when set, else `configured`
    (`tracking.uri`), through store_uri."""
    return store_uri(_user_uri() or configured)


# A tracking server's first answer is awaited this long, with this many retries, backing off
# 1 s, 2 s, ... (MLflow's own defaults, 120 s and 7 retries with a factor of 2, would keep a
# stage waiting some 20 minutes on a server that accepts and never answers); later requests
# (artifact uploads among them) keep MLflow's. The environment's MLFLOW_HTTP_REQUEST_* win.
FIRST_CONTACT = {
    "MLFLOW_HTTP_REQUEST_TIMEOUT": "5",
    "MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2",
    "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
}


@contextlib.contextmanager
def _first_contact(uri: str) -> Iterator[None]:
    """Short HTTP limits (FIRST_CONTACT) while a server `uri` is first reached, and any failure to
    reach the store as one ConfigError naming it."""
    unset = [k for k in FIRST_CONTACT if k not in os.environ]
    if uri.startswith(("http://", "https://")):
        os.environ.update({k: FIRST_CONTACT[k] for k in unset})
    try:
        yield
    except (mlflow.exceptions.MlflowException, OSError) as e:
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ConfigError(f"tracking.uri {uri}: cannot reach the store: {reason}") from e
    finally:
        for k in unset:
            os.environ.pop(k, None)


def setup(uri: str, experiment: str) -> str:
    """Point MLflow at the store and the experiment (made if missing); its id."""
    global _exported
    from_user = _user_uri() is not None
    uri = tracking_uri(uri)
    mlflow.set_tracking_uri(uri)
    _exported = (uri, from_user)
    with _first_contact(uri):
        return _experiment(uri, experiment)


def _experiment(uri: str, experiment: str) -> str:
    """The experiment's id, made if missing and marked as this project's kind."""
    # Alembic logs every schema migration of a fresh SQLite store at INFO: noise in stage logs.
    logging.getLogger("alembic").setLevel(logging.WARNING)
    if uri.startswith(SQLITE) and mlflow.get_experiment_by_name(experiment) is None:
        # MLflow's default artifact root is ./mlruns of the process that creates the experiment:
        # in a `dvc exp run --temp` copy it would vanish with the copy
        artifacts = project_root().resolve() / "mlruns" / experiment
        with contextlib.suppress(mlflow.exceptions.MlflowException):  # made by a parallel stage
            mlflow.create_experiment(experiment, artifact_location=artifacts.as_uri())
    found = mlflow.set_experiment(experiment)
    if found.tags.get("mlflow.experimentKind") != EXPERIMENT_KIND:
        mlflow.MlflowClient().set_experiment_tag(
            found.experiment_id, "mlflow.experimentKind", EXPERIMENT_KIND
        )
    return str(found.experiment_id)


def flatten(params: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"train": {"lr": 1e-4}} -> {"train.lr": 1e-4}, for mlflow.log_params."""
    out: dict[str, Any] = {}
    for key, value in params.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def metric_values(metrics: dict[str, Any]) -> dict[str, float]:
    """A nested metrics file as MLflow metrics: {"fresh/vgg16": {"accuracy": 0.9}} ->
    {"fresh.vgg16.accuracy": 0.9}; text, flags and missing values (None) are left out."""
    return {
        key.replace("/", "."): float(value)
        for key, value in flatten(metrics).items()
        if isinstance(value, (int, float)) and not isinstance(value, bool)
    }


@contextlib.contextmanager
def stage_run(
    name: str,
    params: dict[str, Any],
    tags: dict[str, str] | None = None,
    parent_run_id: str | None = None,
) -> Iterator[mlflow.ActiveRun]:
    """The parent run of one stage invocation, `name` saying what it ran (`prune l2`), tagged
    with the stage (the name's first word) and the git commit. In a sweep member it is the
    member's run; `parent_run_id` nests it under another run (e.g. `make ablate`'s)."""
    stage = name.split()[0]
    all_tags = {"stage": stage, "git_commit": git_commit(), **_owner(), **(tags or {})}
    active = mlflow.active_run()
    member = active is not None and bool(active.data.tags.get(MEMBER_TAG))
    if active is not None and member and active.info.run_id not in _hosting:
        _hosting.add(active.info.run_id)
        mlflow.set_tags(all_tags)
        mlflow.log_params(flatten(params))
        yield active
        return
    fail_dead_runs(stage)
    with mlflow.start_run(
        run_name=name, tags=all_tags, parent_run_id=parent_run_id, nested=active is not None
    ) as run:
        mlflow.log_params(flatten(params))
        reached("mlflow_run")
        yield run


def fail_dead_runs(stage: str) -> list[str]:
    """Mark FAILED the runs of `stage` (its parent and nested runs) still RUNNING although the
    process that opened them on this machine is gone (it was killed); their ids. A run of
    another machine, or of a live process, is left alone: on a shared server it may be
    running."""
    client = mlflow.MlflowClient()
    experiments = [e.experiment_id for e in client.search_experiments()]
    running = client.search_runs(
        experiments,
        f"attributes.status = 'RUNNING' and tags.stage = '{stage}' "
        f"and tags.`{HOST_TAG}` = '{socket.gethostname()}'",
        max_results=10_000,
    )
    dead = [
        r.info.run_id
        for r in running
        if r.data.tags.get(PID_TAG, "").isdigit() and not process_alive(int(r.data.tags[PID_TAG]))
    ]
    for run_id in dead:
        client.set_terminated(run_id, "FAILED")
    if dead:
        logging.getLogger(__name__).warning(
            f"{stage}: {len(dead)} MLflow run(s) of a killed {stage} marked FAILED"
        )
    return dead


@contextlib.contextmanager
def child_run(name: str, tags: dict[str, str]) -> Iterator[mlflow.ActiveRun]:
    parent = mlflow.active_run()
    stage = parent.data.tags.get("stage", "") if parent else ""
    with mlflow.start_run(
        run_name=name,
        nested=True,
        tags={"stage": stage, "git_commit": git_commit(), **_owner(), **tags},
    ) as run:
        yield run
