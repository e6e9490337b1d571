"""The pruned net's recipe, one factor at a time: prune fold 0's fine-tuned net of the picked
method at one ratio and fine-tune it again, printing validation accuracy per epoch (never the
test part). Needs `make run` first (params.yaml, models/finetune, data/).

    uv run python benchmarks/prune_recipe.py                       # the profile's recipe
    uv run python benchmarks/prune_recipe.py prune.epochs=5 prune.lr=2e-3 prune.min_channels=1
    uv run python benchmarks/prune_recipe.py --ratio 0.8 0.85 0.9      # accuracy against size

Each argument list after the script name is one setting (Hydra-style overrides of params.yaml);
`--also "..."` adds further settings to run in the same process. `--params` reads another
params file (its `paths` say where the data and nets are); `--quick` fine-tunes one epoch
(`prune.epochs=1` after each setting's own overrides), to check that the script runs.
"""

from __future__ import annotations

import argparse
import shlex
import time

from aerofdc.artifacts import Artifacts
from aerofdc.config import load_params
from aerofdc.data.datamodule import datamodule_for
from aerofdc.nets.model import count_parameters
from aerofdc.pruning.retrain import prune_and_finetune


def one_setting(params: str, overrides: list[str], criterion: str, ratio: float) -> None:
    cfg = load_params(params, overrides)
    method = Artifacts.of(cfg).require_picked_method()
    datamodule = datamodule_for(cfg, method, 0, score_test=False)
    start = time.perf_counter()
    net, history = prune_and_finetune(
        cfg,
        criterion,
        ratio,
        Artifacts.of(cfg).require_parent(method, 0),
        datamodule,
        cfg.prune.epochs,
        cfg.train.seed,
    )
    curve = " ".join(f"{row['val_acc']:.3f}" for row in history)
    print(
        f"{' '.join(overrides) or '(profile)'} | {criterion} ratio {ratio} | "
        f"{count_parameters(net):,} parameters | "
        f"val acc {history[-1]['val_acc']:.3f} (train {history[-1]['train_acc']:.3f}) | "
        f"{time.perf_counter() - start:.0f} s | per epoch: {curve}",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*")
    parser.add_argument(
        "--also", action="append", default=[], help="another setting, e.g. 'prune.epochs=5'"
    )
    parser.add_argument("--criterion", default="l1")
    parser.add_argument("--ratio", type=float, nargs="+", default=[0.9], help="one or more ratios")
    parser.add_argument("--params", default="params.yaml", help="the params file (params.yaml)")
    parser.add_argument("--quick", action="store_true", help="one epoch each (a check)")
    args = parser.parse_args()
    quick = ["prune.epochs=1"] if args.quick else []
    for overrides in [args.overrides, *(shlex.split(s) for s in args.also)]:
        for ratio in args.ratio:
            one_setting(args.params, overrides + quick, args.criterion, ratio)


if __name__ == "__main__":
    main()
