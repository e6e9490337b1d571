"""Hydra multiruns as MLflow sweeps: one parent run per multirun, one member run per job.

`SweepRun` is a Hydra callback (conf/config.yaml, `hydra.callbacks`): at the start of a
multirun it opens the parent run `sweep <stage> <overrides>` and exports its id, so every job
finds it, whichever launcher runs the jobs (in process, joblib's worker processes, a SLURM node:
each inherits the environment). Each job gets its own workspace in its Hydra output directory,
its inputs linked from the pipeline's (aerofdc.stages.workspace), and runs in its member run,
named and tagged by the job's overrides, so the UI's compare view lines the members up by the
swept values; the stage logs into it (tracking.stage_run).

A member job of several SLURM tasks (DDP: tasks_per_node = train.devices) runs in every task;
the first task alone opens and ends its member run.

A member that fails (a bad value, a missing input, any exception: the runner returns it as
`Failed`) is marked FAILED with its error and the sweep goes on; at the end the parent run is
FAILED too, the failed members are listed, and the multirun exits with status 2.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import Any

import mlflow
from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from aerofdc import progress, tracking
from aerofdc.config import Tracking
from aerofdc.stages.runner import Failed
from aerofdc.stages.workspace import link_inputs

log = logging.getLogger(__name__)

SWEEP_RUN_ENV = "AEROFDC_SWEEP_RUN_ID"
# where a run is stored or what it nests under, not what it varies: left out of run names
_WHERE = ("tracking.", "paths.", "hydra.")


def _tracking(raw: DictConfig) -> tuple[str, str, str | None]:
    """uri, experiment and parent run of a composed config, before (or without) validation."""
    default = Tracking()
    return (
        str(OmegaConf.select(raw, "tracking.uri", default=default.uri)),
        str(OmegaConf.select(raw, "tracking.experiment", default=default.experiment)),
        OmegaConf.select(raw, "tracking.parent_run", default=None),
    )


def run_name(stage: str, overrides: list[str]) -> str:
    """`finetune augment=all_tile cv.fold=0`: the stage and what the job varies."""
    shown = [o for o in overrides if not o.lstrip("+~").startswith(_WHERE)]
    return " ".join([stage, *shown])


def _later_task() -> bool:
    """A SLURM task other than a job's first: submitit runs the job in every task."""
    return os.environ.get("SLURM_PROCID", "0") != "0"


def _split(overrides: list[str]) -> dict[str, str]:
    return dict(o.lstrip("+~").split("=", 1) for o in overrides if "=" in o)


class SweepRun(Callback):
    """The parent MLflow run of a Hydra multirun, and each job's member run under it."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        uri, experiment, parent = _tracking(config)
        experiment_id = tracking.setup(uri, experiment)
        overrides = list(config.hydra.overrides.task)
        stage = str(config.hydra.job.name)
        run = mlflow.MlflowClient().create_run(
            experiment_id,
            run_name=run_name(f"sweep {stage}", overrides),
            tags={
                "stage": stage,
                "sweep": " ".join(overrides),
                "git_commit": tracking.git_commit(),
                **({"mlflow.parentRunId": parent} if parent else {}),
            },
        )
        os.environ[SWEEP_RUN_ENV] = run.info.run_id

    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        if HydraConfig.get().mode != RunMode.MULTIRUN:
            return
        stage = str(config.hydra.job.name)
        link_inputs(config, stage, Path(HydraConfig.get().runtime.output_dir))
        if _later_task():
            return
        uri, experiment, _ = _tracking(config)
        tracking.setup(uri, experiment)
        overrides = list(config.hydra.overrides.task)
        values = _split(overrides)
        mlflow.start_run(
            run_name=run_name(stage, overrides),
            parent_run_id=os.environ.get(SWEEP_RUN_ENV),
            tags={tracking.MEMBER_TAG: "true", "stage": stage, **values},
        )
        mlflow.log_params(values)

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        if HydraConfig.get().mode != RunMode.MULTIRUN or mlflow.active_run() is None:
            return
        status, error = "FINISHED", None
        if job_return.status == JobStatus.FAILED:  # an exception the job did not catch
            error = repr(job_return._return_value)
        else:
            result = job_return.return_value
            error = result.error if isinstance(result, Failed) else None
        if error is not None:
            mlflow.set_tag("error", error)
            status = "FAILED"
        while mlflow.active_run() is not None:  # the member and any run the stage left open
            mlflow.end_run(status)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        run_id = os.environ.pop(SWEEP_RUN_ENV, None)
        if run_id is None:
            return
        client = mlflow.MlflowClient()
        experiment = client.get_run(run_id).info.experiment_id
        members = client.search_runs(
            [experiment], f"tags.mlflow.parentRunId = '{run_id}'", max_results=10_000
        )
        failed = [m for m in members if m.info.status == "FAILED"]
        client.set_terminated(run_id, "FAILED" if failed else "FINISHED")
        if failed:
            progress.show("sweep")
            log.error("%d of %d members failed:", len(failed), len(members))
            for m in failed:
                log.error("  %s: %s", m.info.run_name, m.data.tags.get("error", ""))
            sys.exit(2)
