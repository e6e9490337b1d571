"""DVC stage `generalize` (aerofdc.stages.generalize): `python pipelines/generalize.py --params params.yaml [key=value ...]`
under DVC, or a Hydra app over conf/ without --params (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import generalize
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("generalize", generalize.run)
