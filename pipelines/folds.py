"""DVC stage `folds` (aerofdc.stages.folds). Under DVC:
`python pipelines/folds.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import folds
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("folds", folds.run)
