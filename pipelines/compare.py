"""DVC stage `compare` (aerofdc.stages.compare). Under DVC:
`python pipelines/compare.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import compare
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("compare", compare.run)
