"""DVC stage `simulate` (aerofdc.stages.simulate). Under DVC:
`python pipelines/simulate.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import simulate
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("simulate", simulate.run)
