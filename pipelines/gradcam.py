"""DVC stage `gradcam` (aerofdc.stages.gradcam). Under DVC:
`python pipelines/gradcam.py --params params.yaml [key=value ...]`; without --params, a Hydra
app over conf/ (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import gradcam
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("gradcam", gradcam.run)
