"""The `ablate` stage (aerofdc.stages.ablate): one setting of `make ablate`. Under DVC:
`python pipelines/ablate.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import ablate
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("ablate", ablate.run)
