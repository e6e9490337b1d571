"""`make fidelity`: does a tuning trial rank the pruning ratios as the full re-training does?

For each criterion of `prune.criteria` and each ratio of `--ratios`, fold 0's fine-tuned net of
the picked method is pruned and re-trained twice (aerofdc.pruning.retrain), both scored on fold
0's validation part (the test parts stay held out):

- as a tuning trial does (aerofdc.pruning.study): `tune.epochs` on `tune.train_fraction` of
  the training windows, seed `tune.seed`; or with `tune.prefix` the first `tune.epochs` of the
  re-training below;
- as the prune stage does: `prune.epochs` on the whole training part, seed `train.seed`.

The Spearman rank correlation of the two over the ratios is the criterion's fidelity:
reports/prune/fidelity.csv (a row per criterion), fidelity_points.csv, fidelity.png, and one
MLflow run. Each re-training is kept as a row file under `--rows`, named by a digest of what
shapes it, so trying another trial recipe (`make fidelity FIDELITY="tune.epochs=4"`) runs only
the trials. Needs `make run` first (params.yaml, data/, models/finetune).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

import mlflow
import pandas as pd

from aerofdc import progress, tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config, load_params, tracked
from aerofdc.data.datamodule import SdiDataModule, datamodule_for
from aerofdc.errors import ConfigError
from aerofdc.io import digest, sha256_file, write_text
from aerofdc.nets.model import count_parameters
from aerofdc.pruning.prune import check_pruning
from aerofdc.pruning.retrain import (
    prune_and_finetune,
    pruned_parent,
    trial_distils,
    trial_finetune,
    trial_seed,
)
from aerofdc.report.fidelity import POINT_COLUMNS, figure, patience_table, summary
from aerofdc.report.figure import save_figure

log = logging.getLogger("aerofdc.studies.fidelity")  # not __name__: as `python -m` it is __main__

RATIOS = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95)  # across [0.5, 0.95]: from 1/4 of the parent to ~1/400
ROWS = Path("data") / "fidelity"


def trial_recipe(cfg: Config) -> str:
    tu, share = cfg.tune, cfg.prune.classifier_ratio
    hidden = "" if share is None else f", hidden Linear layers pruned at {share:g}"
    distilled = ", distilled" if trial_distils(cfg) else ""
    if tu.prefix:
        return f"the first {tu.epochs} of the full re-training's epochs{distilled}{hidden}"
    return f"{tu.epochs} epochs on {tu.train_fraction:g} of the training windows{distilled}{hidden}"


def full_recipe(cfg: Config) -> str:
    p = cfg.prune
    distilled = (
        f", distilling the parent (weight {p.distill_weight:g}, T {p.distill_temperature:g})"
        if p.distill_weight > 0
        else ", not distilled"
    )
    return f"{p.epochs} epochs on all the training windows{distilled}"


class Retrainer:
    """Fold 0's parent of the picked method, pruned and re-trained: the parent found and hashed
    once, a datamodule per share of the training windows built on first need (as a study's
    trials share theirs), each re-training a row file under `rows`."""

    def __init__(self, cfg: Config, rows: Path):
        art = Artifacts.of(cfg)
        self.cfg, self.rows = cfg, rows
        self.method = art.require_picked_method()
        self.parent = art.require_parent(self.method, 0)
        self.parent_sha = sha256_file(self.parent)
        self.datamodules: dict[float, SdiDataModule] = {}

    def __call__(self, criterion: str, ratio: float, kind: str) -> dict[str, Any]:
        """Pruned by `criterion` at `ratio` and re-trained as a `trial` or `full`: its
        parameters, validation accuracy and seconds (read back when its row file exists)."""
        cfg, tu, p = self.cfg, self.cfg.tune, self.cfg.prune
        epochs, fraction, seed, distill = (
            (tu.epochs, tu.train_fraction, trial_seed(cfg), trial_distils(cfg))
            if kind == "trial"
            else (p.epochs, 1.0, cfg.train.seed, p.distill_weight > 0)
        )
        shapes = {
            "parent": self.parent_sha,
            "criterion": criterion,
            "ratio": ratio,
            "epochs": epochs,
            "train_fraction": fraction,
            "seed": seed,
            "prune": {
                "lr": p.lr,
                "min_channels": p.min_channels,
                "taylor_batches": p.taylor_batches,
                # rows of the paper's uniform ratio kept from before the setting existed
                **(
                    {"classifier_ratio": p.classifier_ratio}
                    if p.classifier_ratio is not None
                    else {}
                ),
                # a re-training that distils says so; one that does not keeps the rows (full)
                # made before the setting existed
                **({"distill": [p.distill_weight, p.distill_temperature]} if distill else {}),
            },
            # trial rows made before the trials could distil (they distilled unasked) are not
            # read back
            **({"trial_recipe": 2} if kind == "trial" else {}),
            **({"schedule_epochs": p.epochs} if kind == "trial" and tu.prefix else {}),
            "train": tracked(cfg.train),
        }
        row_file = self.rows / f"{digest(shapes, 16)}.json"
        if row_file.is_file():
            return json.loads(row_file.read_text())
        if fraction not in self.datamodules:
            self.datamodules[fraction] = datamodule_for(
                cfg, self.method, 0, score_test=False, train_fraction=fraction
            )
        started = time.perf_counter()
        datamodule = self.datamodules[fraction]
        if kind == "trial":  # as aerofdc.pruning.study's trials do
            net = pruned_parent(cfg, criterion, ratio, self.parent, datamodule, seed)
            history = trial_finetune(cfg, net, datamodule, self.parent)
        else:  # as the prune stage does
            net, history = prune_and_finetune(
                cfg, criterion, ratio, self.parent, datamodule, epochs, seed
            )
        row = {
            "parameters": count_parameters(net),
            "val_acc": history[-1]["val_acc"],
            "seconds": time.perf_counter() - started,
            "curve": [h["val_acc"] for h in history],
        }
        log.info(
            f"{criterion} ratio {ratio:g} {kind}: {row['parameters']:,} parameters, "
            f"val acc {row['val_acc']:.3f} ({row['seconds']:.0f} s)"
        )
        write_text(row_file, json.dumps(row, indent=2))
        return row


def measure(
    cfg: Config, ratios: list[float], rows: Path
) -> tuple[pd.DataFrame, dict[str, list[list[float]]]]:
    """One row per criterion x ratio (report.fidelity.POINT_COLUMNS), and per criterion each
    full re-training's validation accuracy epoch by epoch (where every row kept one)."""
    retrained = Retrainer(cfg, rows)
    points = []
    curves: dict[str, list[list[float]]] = {}
    for criterion in cfg.prune.criteria:
        for ratio in ratios:
            trial = retrained(criterion, ratio, "trial")
            full = retrained(criterion, ratio, "full")
            if "curve" in full:
                curves.setdefault(criterion, []).append(full["curve"])
            points.append(
                (
                    criterion,
                    ratio,
                    full["parameters"],
                    trial["val_acc"],
                    trial["seconds"],
                    full["val_acc"],
                    full["seconds"],
                )
            )
    return pd.DataFrame(points, columns=list(POINT_COLUMNS)), {
        c: v for c, v in curves.items() if len(v) == len(ratios)
    }


def run(cfg: Config, ratios: list[float], rows: Path) -> pd.DataFrame:
    """Measure, write the reports and the MLflow run; the table of rho per criterion."""
    art = Artifacts.of(cfg)
    recipe = trial_recipe(cfg)
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    params = {"trial_recipe": recipe, "full_recipe": full_recipe(cfg), "ratios": ratios}
    with tracking.stage_run("fidelity", params):
        points, curves = measure(cfg, ratios, rows)
        rho = summary(points, recipe, full_recipe(cfg), curves)
        write_text(
            art.report("fidelity", "points"), points.to_csv(index=False, float_format="%.4f")
        )
        write_text(art.report("fidelity", "table"), rho.to_csv(index=False, float_format="%.4f"))
        write_text(
            art.report("fidelity", "patience"),
            patience_table(curves).to_csv(index=False, float_format="%.4f"),
        )
        save_figure(figure(points, rho, recipe), art.report("fidelity", "figure"))
        mlflow.log_metrics({f"rho_{r.criterion}": r.spearman_rho for r in rho.itertuples()})
        for path in art.reports_of("fidelity"):
            mlflow.log_artifact(str(path))
    return rho


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*", help="key=value over params.yaml (the trials')")
    parser.add_argument("--params", default="params.yaml", help="the params file (params.yaml)")
    parser.add_argument("--ratios", type=float, nargs="+", default=list(RATIOS))
    parser.add_argument("--rows", type=Path, default=ROWS, help="where each re-training is kept")
    args = parser.parse_args(argv)

    def study() -> None:
        if len(args.ratios) < 2 or not all(0 < r < 1 for r in args.ratios):
            raise ConfigError(f"--ratios: at least 2 in (0, 1), got {args.ratios}")
        cfg = load_params(args.params, args.overrides)
        check_pruning(cfg)
        rho = run(cfg, sorted(args.ratios), args.rows)
        for line in rho.to_string(index=False).splitlines():
            log.info("%s", line)

    return progress.command("fidelity", study)


if __name__ == "__main__":
    sys.exit(main())
