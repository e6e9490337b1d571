"""The prune stage for one criterion: tune the ratio with Optuna on fold 0, then prune every
fold's fine-tuned net and fine-tune it again (the paper's three stages: pre-train, prune,
fine-tune), cross-validated like Table 4.

Writes models/pruned/<criterion>/ (fold<k>.pt model files, fold<k>_history.csv, summary.json)
and reports/prune/<criterion>_tuning.csv and .png (every Optuna trial).

Several workers may share one study (a PostgreSQL `tune.storage`): the stage is worker 0, and
`tune.worker=1`, `2`, ... start extra workers that only run trials and write nothing. Together
they run `tune.trials` trials; worker 0 waits for the others' last trials before it chooses.
"""

from __future__ import annotations

import json
import logging
from typing import Any

import mlflow
import pandas as pd

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data.datamodule import datamodule_for
from aerofdc.data.folds import check_splitters
from aerofdc.io import atomic_dir, write_text
from aerofdc.logs.detect import choose_rule, validation_spans
from aerofdc.nets.model import count_parameters
from aerofdc.nets.modelfile import load_model_file, save_model_file
from aerofdc.nets.train import check_train
from aerofdc.pruning.prune import check_pruning
from aerofdc.pruning.retrain import prune_and_finetune
from aerofdc.pruning.study import TUNING_COLUMNS, tune_ratio, tune_study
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
    folds: list[dict[str, Any]] = []
    spans = validation_spans(Artifacts.of(cfg))  # the detector's rule is chosen on these
    with atomic_dir(Artifacts.of(cfg).pruned(criterion)) as out:
        for fold in cfg.folds_to_run():
            parent = Artifacts.of(cfg).require_parent(method, fold)
            with tracking.child_run(
                f"prune {criterion} fold {fold}",
                {
                    "criterion": criterion,
                    "fold": str(fold),
                    "method": method,
                    "splitter": cfg.cv.splitter,
                },
            ):
                datamodule = datamodule_for(cfg, method, fold)
                net, history = prune_and_finetune(
                    cfg,
                    criterion,
                    ratio,
                    parent,
                    datamodule,
                    cfg.prune.epochs,
                    cfg.train.seed + fold,
                )
                _, meta = load_model_file(parent)
                meta = meta.replace(criterion=criterion, ratio=ratio, parent=str(parent))
                rule, rules = choose_rule(net.eval(), meta, spans, cfg.sdi.min_fault_s)
                rules.to_csv(out / f"fold{fold}_persistence.csv", index=False, float_format="%.4f")
                save_model_file(
                    out / f"fold{fold}.pt", net, meta.replace(persistence=rule.to_dict())
                )
                pd.DataFrame(history).to_csv(out / f"fold{fold}_history.csv", index=False)
                for row in history:
                    mlflow.log_metrics(
                        {k: v for k, v in row.items() if k != "epoch"}, step=int(row["epoch"])
                    )
                last = history[-1]
                summary: dict[str, Any] = {
                    "fold": fold,
                    "parameters": count_parameters(net),
                    "persistence": rule.to_dict(),
                    "val_acc": last["val_acc"],
                    "test_acc": last["test_acc"],
                    "test_f1": last["test_f1"],
                }
                mlflow.log_metrics(
                    {"parameters": summary["parameters"], "last_val_acc": summary["val_acc"]}
                )
                folds.append(summary)
                log.info(
                    f"{criterion} fold {fold}: {summary['parameters']:,} parameters, "
                    f"val acc {summary['val_acc']:.3f}, test acc {summary['test_acc']:.3f}; "
                    f"detector rule {rule.k} of {rule.n} windows at P(fault) >= {rule.threshold:g}"
                )
        write_text(
            out / "summary.json",
            json.dumps(
                {
                    "criterion": criterion,
                    "method": method,
                    "ratio": ratio,
                    "ratio_source": source,
                    "param_budget": budget,
                    "splitter": cfg.cv.splitter,
                    "folds": folds,
                    # the trials' Pareto front (fold 0 validation, the trial recipe)
                    "front": json.loads(
                        trials[trials.on_front.astype(bool)].to_json(orient="records")
                    ),
                },
                indent=2,
            )
            + "\n",
        )
