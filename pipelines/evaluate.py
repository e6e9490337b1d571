"""DVC stage `evaluate` (aerofdc.stages.evaluate). Under DVC:
`python pipelines/evaluate.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import evaluate
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("evaluate", evaluate.run)
