"""The prune stage for one criterion: tune the ratio with Optuna on fold 0, then prune every
fold's fine-tuned net and fine-tune it again (the paper's three stages: pre-train, prune,
fine-tune), cross-validated like Table 4. Two nets are read off the trials' size-accuracy front:
the budget net, the most accurate inside the paper's parameter budget, and the near net, the
smallest whose full re-training on fold 0 comes within `prune.near_points` of the parent's
validation accuracy (a bisection on the ratio, between the budget net and the net holding
`prune.near_share` of the parent's parameters, re-training each net it tries once).

Writes models/pruned/<criterion>/ (the budget net's fold<k>.pt model files and
fold<k>_history.csv, the near net's near_fold<k>.pt and near_fold<k>_history.csv, summary.json)
and reports/prune/<criterion>_tuning.csv and .png (every Optuna trial).

Several workers may share one study (a PostgreSQL `tune.storage`): the stage is worker 0, and
`tune.worker=1`, `2`, ... start extra workers that only run trials and write nothing. Together
they run `tune.trials` trials; worker 0 waits for the others' last trials before it chooses.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import mlflow
import pandas as pd

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data.folds import check_splitters
from aerofdc.io import atomic_dir, write_text
from aerofdc.logs.detect import choose_rule, validation_spans
from aerofdc.logs.persistence import Rule
from aerofdc.nets.model import count_parameters
from aerofdc.nets.modelfile import load_model_file, save_model_file
from aerofdc.nets.train import check_train
from aerofdc.pruning.front import smallest_passing
from aerofdc.pruning.prune import check_pruning
from aerofdc.pruning.retrain import RetrainedNets
from aerofdc.pruning.study import TUNING_COLUMNS, ratio_for_size, tune_ratio, tune_study
from aerofdc.report.training_figures import plot_tuning

log = logging.getLogger(__name__)


def run(cfg: Config) -> None:
    """Every configured criterion, each under its own parent MLflow run."""
    check_splitters(cfg)
    check_train(cfg)
    check_pruning(cfg)
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    method = Artifacts.of(cfg).require_picked_method()
    worker = cfg.tune.worker
    for criterion in cfg.prune.criteria:
        with tracking.stage_run(
            f"prune {criterion}",
            {"profile": cfg.profile, "criterion": criterion, "method": method},
            {
                "criterion": criterion,
                "method": method,
                **({"tune_worker": str(worker)} if worker else {}),
            },
        ):
            run_criterion(cfg, criterion, method)


def run_criterion(cfg: Config, criterion: str, method: str) -> None:
    """Tune, prune and fine-tune every fold; an extra worker (`tune.worker` >= 1) only runs its
    share of the tuning trials and writes nothing."""
    unpruned, _ = load_model_file(Artifacts.of(cfg).require_parent(method, 0))
    budget = round(cfg.tune.param_budget_fraction * count_parameters(unpruned))
    if cfg.tune.worker > 0:
        tune_study(cfg, criterion, method, budget)
        return
    art = Artifacts.of(cfg)
    csv, png = art.tuning(criterion, ".csv"), art.tuning(criterion, ".png")
    csv.parent.mkdir(parents=True, exist_ok=True)
    if cfg.prune.ratio is None:
        ratio, trials = tune_ratio(cfg, criterion, method, budget)
        trials.to_csv(csv, index=False, float_format="%.5f")
        plot_tuning(
            trials,
            budget,
            f"{criterion}: Optuna trials on fold 0 (validation)",
            png,
        )
        mlflow.log_artifact(str(csv))
        mlflow.log_artifact(str(png))
        source = "optuna"
    else:
        ratio, source = cfg.prune.ratio, "config"
        trials = pd.DataFrame(columns=list(TUNING_COLUMNS))
        trials.to_csv(csv, index=False)
        plot_tuning(
            trials,
            budget,
            f"{criterion}: ratio {ratio} fixed by prune.ratio (no tuning)",
            png,
        )
    mlflow.log_params({"ratio": ratio, "ratio_source": source, "param_budget": budget})
    log.info(f"{criterion}: ratio {ratio:.3f} ({source}); budget {budget:,} parameters")
    retrained = RetrainedNets(cfg, criterion, method)
    near, points = None, cfg.prune.near_points
    found: dict[str, Any] = {}
    if source == "optuna" and points is not None:
        near, found = _near_ratio(cfg, ratio, retrained, points)
    ratios = {"budget": ratio} | ({} if near is None else {"near": near})
    spans = validation_spans(art)  # the detector's rule is chosen on these
    rules: dict[tuple[int, float], tuple[Rule, pd.DataFrame]] = {}  # near = budget: one choice
    with atomic_dir(art.pruned(criterion)) as out:
        folds = {
            net: [
                _save(
                    cfg,
                    retrained,
                    fold,
                    r,
                    out / art.pruned_model(criterion, fold, net).name,
                    spans,
                    rules,
                )
                for fold in cfg.folds_to_run()
            ]
            for net, r in ratios.items()
        }
        summary = {
            "criterion": criterion,
            "method": method,
            "ratio": ratio,
            "ratio_source": source,
            "param_budget": budget,
            "splitter": cfg.cv.splitter,
            "folds": folds["budget"],
            # the smallest net near the parent (prune.near_points), null if not searched
            "near": {**found, "folds": folds.get("near", [])} if found else None,
            # the trials' Pareto front (fold 0 validation, the trial recipe)
            "front": json.loads(trials[trials.on_front.astype(bool)].to_json(orient="records")),
        }
        write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")


def _near_ratio(
    cfg: Config, budget_ratio: float, retrained: RetrainedNets, points: float
) -> tuple[float | None, dict[str, Any]]:
    """The ratio of the smallest net whose fold-0 re-training comes within `points`
    (prune.near_points) of the parent's validation accuracy, no larger than prune.near_share of
    the parent's parameters (None: that one falls short too); and what the search found
    (summary.json's `near`)."""
    art = Artifacts.of(cfg)
    finetuned = art.require(art.fold_file(retrained.method, 0, "summary"), "finetune")
    floor = json.loads(finetuned.read_text())["val_acc"] - points / 100
    parent = art.require_parent(retrained.method, 0)
    unpruned, _ = load_model_file(parent)
    share = cfg.prune.near_share
    largest = ratio_for_size(cfg, parent, round(share * count_parameters(unpruned)))

    def passes(ratio: float) -> bool:
        return retrained(0, ratio)[1][-1]["val_acc"] >= floor

    near = smallest_passing(budget_ratio, largest, passes, cfg.prune.near_retrains)
    tried = retrained.scores(0)
    log.info(
        f"{retrained.criterion}: near net "
        + ("none" if near is None else f"at ratio {near:.3f}")
        + f" (fold-0 validation >= {floor:.4f}, at most {share:.0%} of the parent's parameters;"
        f" {len(tried)} nets re-trained)"
    )
    return near, {"ratio": near, "val_acc_floor": floor, "share": share, "tried": tried}


def _save(
    cfg: Config,
    retrained: RetrainedNets,
    fold: int,
    ratio: float,
    path: Path,
    spans: Any,
    chosen: dict[tuple[int, float], tuple[Rule, pd.DataFrame]],
) -> dict[str, Any]:
    """The re-trained net of `fold` at `ratio` as a model file at `path`, with the detector's
    rule chosen on `spans` (its history and the rule's candidates beside it, named after
    path's stem; `chosen` keeps each net's rule, so the same net saved twice is scored once);
    its summary row."""
    net, history = retrained(fold, ratio)
    parent = Artifacts.of(cfg).require_parent(retrained.method, fold)
    _, meta = load_model_file(parent)
    meta = meta.replace(criterion=retrained.criterion, ratio=ratio, parent=str(parent))
    if (fold, ratio) not in chosen:
        chosen[fold, ratio] = choose_rule(net.eval(), meta, spans, cfg.sdi.min_fault_s)
    rule, rules = chosen[fold, ratio]
    beside = path.with_name(f"{path.stem}_persistence.csv")
    rules.to_csv(beside, index=False, float_format="%.4f")
    save_model_file(path, net, meta.replace(persistence=rule.to_dict()))
    pd.DataFrame(history).to_csv(path.with_name(f"{path.stem}_history.csv"), index=False)
    log.info(
        f"{retrained.criterion} fold {fold}: {path.name}, detector rule {rule.k} of {rule.n} "
        f"windows at P(fault) >= {rule.threshold:g}"
    )
    last = history[-1]
    return {
        "fold": fold,
        "ratio": ratio,
        "parameters": count_parameters(net),
        "persistence": rule.to_dict(),
        **{k: last[k] for k in ("val_acc", "test_acc", "test_f1")},
    }
