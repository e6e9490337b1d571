"""Entry point shared by every pipelines/ script.

Under DVC a stage runs as `python pipelines/NAME.py --params params.yaml [key=value ...]`
and reads the composed config that DVC tracks (a DVC `foreach` stage narrows it with
dotted overrides, e.g. `augment.methods=[all_tile]`). Without `--params` the same script is a
Hydra app over
conf/ (`python pipelines/NAME.py profile=smoke sdi.stride_s=1`, `-m` for sweeps).
Either way the config is validated first, and a bad value or input file ends the run with
one line on stderr and exit status 2. A multirun job writes under its own Hydra output
directory, never into the pipeline's paths (Config.under), and a failure fails that job's
MLflow member run only: the sweep goes on. Both are the Hydra callback's work
(aerofdc.stages.sweep.SweepRun links a job's inputs into its directory), which this module
does not import: DVC stages never load MLflow or the sweep's code.
"""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable
from typing import NamedTuple

from aerofdc import progress
from aerofdc.config import CONF_DIR, Config, load_params, reads_recorded_for, validate
from aerofdc.errors import ConfigError, InputError


class Failed(NamedTuple):
    """What a failed multirun job returns to Hydra: the sweep goes on, and the job's MLflow
    member run is marked FAILED with `error` (aerofdc.stages.sweep.SweepRun.on_job_end)."""

    error: str


def _guarded(name: str, fn: Callable[[Config], object], load: Callable[[], Config]) -> None:
    try:
        cfg = load()
        with reads_recorded_for(name, cfg):
            fn(cfg)
    except (ConfigError, InputError) as e:
        sys.exit(progress.refuse(e))  # SystemExit passes through Hydra's own error report


def _sweep_job(fn: Callable[[Config], object], load: Callable[[], Config]) -> None | Failed:
    """One multirun job: a failure is reported and returned, not raised, since Hydra's sweeper
    would end the sweep on an exception (or on SystemExit) before its end-of-sweep callbacks."""
    try:
        fn(load())
    except (ConfigError, InputError) as e:
        progress.refuse(e)
        return Failed(str(e))
    except Exception as e:  # a bug, not a bad value: its traceback, and the sweep goes on
        traceback.print_exc()
        return Failed(f"{type(e).__name__}: {e}")
    return None


def run_stage(name: str, fn: Callable[[Config], object]) -> None:
    argv = sys.argv[1:]
    if argv[:1] == ["--params"]:
        if len(argv) < 2:
            sys.exit(f"{name}: error: usage: --params PARAMS.yaml [key=value ...]")
        progress.show(name)
        _guarded(name, fn, lambda: load_params(argv[1], overrides=argv[2:]))
        return
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode
    from omegaconf import DictConfig

    def app(raw: DictConfig) -> None | Failed:
        if HydraConfig.get().mode == RunMode.MULTIRUN:
            job_dir = HydraConfig.get().runtime.output_dir  # its inputs linked there (SweepRun)
            return _sweep_job(fn, lambda: validate(raw).under(job_dir))
        _guarded(name, fn, lambda: validate(raw))
        return None

    # Hydra names the job after the module of its task function: the calling pipelines/ script,
    # not this file (the name of the job's log file and of the sweep's MLflow runs)
    app.__module__ = f"pipelines.{name}"
    hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")(app)()
