"""DVC stage `augment` (aerofdc.stages.augment): `python pipelines/augment.py --params params.yaml [key=value ...]`
under DVC, or a Hydra app over conf/ without --params (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import augment
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("augment", augment.run)
