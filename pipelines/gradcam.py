"""DVC stage `gradcam` (aerofdc.stages.gradcam): `python pipelines/gradcam.py --params params.yaml [key=value ...]`
under DVC, or a Hydra app over conf/ without --params (`-m` sweeps); see aerofdc.stages.runner."""

from aerofdc.stages import gradcam
from aerofdc.stages.runner import run_stage

if __name__ == "__main__":
    run_stage("gradcam", gradcam.run)
