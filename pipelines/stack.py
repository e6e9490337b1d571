"""DVC stage `stack` (aerofdc.stages.stack). Under DVC:
`python pipelines/stack.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import stack
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("stack", stack.run)
