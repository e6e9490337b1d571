"""DVC stage `prune` (aerofdc.stages.prune). Under DVC:
`python pipelines/prune.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import prune
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("prune", prune.run)
