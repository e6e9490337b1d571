"""DVC stage `ablate` (aerofdc.stages.ablate): `python pipelines/ablate.py --params params.yaml [key=value ...]`
under DVC, or a Hydra app over conf/ without --params (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import ablate
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("ablate", ablate.run)
