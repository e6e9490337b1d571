"""DVC stage `gradcam`: Grad-CAM of the best pruned net and its unpruned parent on fold-0
test windows of every fault class, figures like the paper's Figs. 7-8, and scores of how much
of each map falls on the injected fault (aerofdc.gradcam_report).
"""

from aerofdc import gradcam_report
from aerofdc.config import Config
from aerofdc.stage import run_stage


def main(cfg: Config) -> None:
    gradcam_report.run(cfg)


if __name__ == "__main__":
    run_stage("gradcam", main)
