"""Entry point shared by every pipelines/ script.

Under DVC a stage runs as `python pipelines/NAME.py --params params.yaml [key=value ...]`
and reads the composed config that DVC tracks (a DVC `foreach` stage narrows it with
dotted overrides, e.g. `augment.methods=[all_tile]`). Without `--params` the same script is a
Hydra app over
conf/ (`python pipelines/NAME.py profile=smoke sdi.stride_s=1`, `-m` for sweeps).
Either way the config is validated first, and a bad value or input file ends the run with
one line on stderr and exit status 2.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

from aerofdc.config import CONF_DIR, Config, load_params, validate
from aerofdc.errors import ConfigError, InputError


def _guarded(name: str, fn: Callable[[Config], None], load: Callable[[], Config]) -> None:
    try:
        fn(load())
    except (ConfigError, InputError) as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        sys.exit(2)  # SystemExit passes through Hydra's own error report


def run_stage(name: str, fn: Callable[[Config], None]) -> None:
    argv = sys.argv[1:]
    if argv[:1] == ["--params"]:
        if len(argv) < 2:
            sys.exit(f"{name}: error: usage: --params PARAMS.yaml [key=value ...]")
        _guarded(name, fn, lambda: load_params(argv[1], overrides=argv[2:]))
        return
    import hydra
    from omegaconf import DictConfig

    @hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
    def app(raw: DictConfig) -> None:
        _guarded(name, fn, lambda: validate(raw))

    app()
