"""DVC stage `finetune` (aerofdc.stages.finetune). Under DVC:
`python pipelines/finetune.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import finetune
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("finetune", finetune.run)
