"""DVC stage `inject` (aerofdc.stages.inject). Under DVC:
`python pipelines/inject.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import inject
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("inject", inject.run)
