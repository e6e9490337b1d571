"""DVC stage `augment` (aerofdc.stages.augment). Under DVC:
`python pipelines/augment.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import augment
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("augment", augment.run)
