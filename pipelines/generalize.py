"""DVC stage `generalize` (aerofdc.stages.generalize). Under DVC:
`python pipelines/generalize.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import generalize
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("generalize", generalize.run)
