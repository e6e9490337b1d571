"""DVC stage `prune` (one per criterion in prune.criteria, a DVC foreach): tune the pruning
ratio with Optuna on fold 0 (unless prune.ratio is set), prune every fold's fine-tuned net of
the method compare picked, and fine-tune it again (aerofdc.prune_folds).

As a Hydra app it sweeps without DVC: python pipelines/prune.py -m prune=random,l1,l2,taylor
"""

from aerofdc import prune_folds
from aerofdc.config import Config
from aerofdc.stage import run_stage


def main(cfg: Config) -> None:
    prune_folds.run(cfg)


if __name__ == "__main__":
    run_stage("prune", main)
