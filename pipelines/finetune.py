"""DVC stage `finetune` (a matrix over augment.methods x cv.folds): fine-tune VGG16-FDC with
Lightning on one method x fold, scoring the test part after every epoch (the paper's Table 4
protocol), resuming an interrupted fold, logging to MLflow.

Writes models/finetune/<method>/fold<k>/ (last.ckpt, history.csv, model.pt, summary.json,
curves.png; see aerofdc.finetune). As a Hydra app it sweeps without DVC:
    python pipelines/finetune.py -m augment=all_tile,all_repeat cv.fold=0,1
"""

from aerofdc import finetune
from aerofdc.config import Config
from aerofdc.stage import run_stage


def main(cfg: Config) -> None:
    finetune.run(cfg)


if __name__ == "__main__":
    run_stage("finetune", main)
