"""`make ablate` runs this per setting (aerofdc.ablation): fold 0 of every splitter in
`ablate.splitters`, scored on validation data, one nested MLflow run. As a Hydra app it
sweeps training factors: python pipelines/ablate.py -m model.arch=vgg16,vgg16_bn
"""

from aerofdc import ablation
from aerofdc.config import Config
from aerofdc.stage import run_stage


def main(cfg: Config) -> None:
    ablation.run(cfg)


if __name__ == "__main__":
    run_stage("ablate", main)
