"""DVC stage `simulate` (aerofdc.stages.simulate): `python pipelines/simulate.py --params params.yaml [key=value ...]`
under DVC, or a Hydra app over conf/ without --params (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import simulate
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("simulate", simulate.run)
