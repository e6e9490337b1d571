"""`make params`: params.yaml, conf/ composed for a profile and checked by every module that owns
a section of it (config's schema first), then written; nothing is written when a check fails.

    python -m aerofdc.params --profile cpu -o params.yaml

A stage checks only the sections it uses (aerofdc.stages); this is the one place that knows
them all, so `make run` stops on a bad value before the first stage.
"""

from __future__ import annotations

import argparse
import sys

from omegaconf import OmegaConf

from aerofdc import progress
from aerofdc.config import DEFAULT_PROFILE, PROFILES, Config, params_yaml, validate
from aerofdc.data.augment import check_augment
from aerofdc.data.folds import check_ablate_splitters, check_splitters
from aerofdc.data.sdi import check_sdi
from aerofdc.errors import ConfigError
from aerofdc.explain.gradcam import check_gradcam
from aerofdc.io import write_text
from aerofdc.nets.kinds import check_kinds
from aerofdc.nets.model import check_model
from aerofdc.nets.train import check_train
from aerofdc.pruning.prune import check_pruning
from aerofdc.sim.simulate import check_flights

CHECKS = (
    check_flights,
    check_sdi,
    check_augment,
    check_splitters,
    check_ablate_splitters,
    check_model,
    check_train,
    check_pruning,
    check_gradcam,
    check_kinds,
)


def check_all(cfg: Config) -> Config:
    """`cfg` checked by every section's owner; raises ConfigError naming the key."""
    for check in CHECKS:
        check(cfg)
    return cfg


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Write the composition of conf/ (params.yaml).")
    parser.add_argument("--profile", default=DEFAULT_PROFILE, choices=PROFILES)
    parser.add_argument("-o", "--output", help="file to write (default: stdout)")
    args = parser.parse_args(argv)

    def write() -> None:
        text = params_yaml(args.profile)
        try:
            check_all(validate(OmegaConf.create(text)))
        except ConfigError as e:
            raise ConfigError(f"conf/ (profile {args.profile}): {e}") from None
        if args.output:
            write_text(args.output, text)
        else:
            sys.stdout.write(text)  # the command's output: the composition itself

    return progress.command("params", write)


if __name__ == "__main__":
    sys.exit(main())
