"""The prune stage for one criterion: tune the ratio with Optuna on fold 0, then prune every
fold's fine-tuned net and fine-tune it again (the paper's three stages: pre-train, prune,
fine-tune), cross-validated like Table 4.

Writes models/pruned/<criterion>/ (fold<k>.pt model files, fold<k>_history.csv, summary.json)
and reports/prune/<criterion>_tuning.csv and .png (every Optuna trial).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from pathlib import Path
from typing import Any

import lightning as L
import mlflow
import optuna
import pandas as pd
import torch

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config, as_dict
from aerofdc.data.datamodule import SdiDataModule, datamodule_for
from aerofdc.data.folds import check_splitters
from aerofdc.errors import InputError
from aerofdc.io import atomic_dir, sha256_file, write_text
from aerofdc.logs.detect import choose_rule, validation_spans
from aerofdc.nets.latency import latency_ms
from aerofdc.nets.model import count_parameters
from aerofdc.nets.modelfile import load_model_file, save_model_file
from aerofdc.nets.train import check_train, fdc_module, fit
from aerofdc.pruning.prune import check_pruning, importance_for, prune
from aerofdc.report.training_figures import plot_tuning


def prune_and_finetune(
    cfg: Config,
    criterion: str,
    ratio: float,
    parent: Path,
    datamodule: SdiDataModule,
    epochs: int,
    seed: int,
) -> tuple[torch.nn.Module, list[dict[str, float]]]:
    """Load `parent`, prune `ratio` of its channels by `criterion`, fine-tune `epochs` epochs."""
    L.seed_everything(seed, verbose=False)
    net, _ = load_model_file(parent)
    importance = importance_for(criterion)
    if criterion == "taylor":
        datamodule.setup("fit")
        loader = datamodule.train_dataloader()
        importance.accumulate(
            net, (datamodule.images(b) for b in itertools.islice(loader, cfg.prune.taylor_batches))
        )
    size = cfg.augment.image_size
    prune(net, importance, ratio, torch.zeros(1, 1, size, size), cfg.prune.min_channels)
    net.train()  # Lightning keeps each submodule's mode: dropout must be on for fine-tuning
    t = cfg.train
    module = fdc_module(net, t, lr=cfg.prune.lr or t.lr)
    fit(module, datamodule, t, epochs, progress=False)
    return net, module.history


def _study_name(cfg: Config, criterion: str, parent: Path) -> str:
    """Same parent net and settings -> same study, so a rerun only adds missing trials."""
    p = cfg.prune
    settings = {
        "tune": as_dict(cfg.tune),
        "prune": {"taylor_batches": p.taylor_batches, "lr": p.lr, "min_channels": p.min_channels},
        "train": as_dict(cfg.train),
        "parent": sha256_file(parent),
    }
    settings["tune"].pop("storage")
    settings["tune"].pop("trials")  # more trials extend the same study
    digest = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]
    return f"prune-{criterion}-{digest}"


def tune_ratio(cfg: Config, criterion: str, method: str, budget: int) -> tuple[float, pd.DataFrame]:
    """The Optuna-tuned ratio for `criterion` (fold 0's train/val split) and the trials table."""
    tu = cfg.tune
    parent = Artifacts.of(cfg).require_parent(method, 0)
    # tuning never sees test data, and may fine-tune on a subset of the training part
    datamodule = datamodule_for(cfg, method, 0, score_test=False, train_fraction=tu.train_fraction)
    pareto = tu.objective == "pareto"
    # n_startup_trials: Optuna's default (10 random trials) would leave a shorter study all random
    sampler = optuna.samplers.TPESampler(
        seed=tu.seed,
        n_startup_trials=tu.startup_trials,
        constraints_func=lambda trial: [trial.user_attrs["parameters"] - budget],
    )
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name=_study_name(cfg, criterion, parent),
        storage=tracking.store_uri(tu.storage),
        load_if_exists=True,
        sampler=sampler,
        directions=["maximize", "minimize"] if pareto else ["maximize"],
    )

    def objective(trial: optuna.Trial) -> float | tuple[float, float]:
        ratio = trial.suggest_float("ratio", tu.ratio_min, tu.ratio_max)
        with tracking.child_run(
            f"tune {criterion} trial {trial.number}",
            {"criterion": criterion, "trial": str(trial.number), "method": method},
        ):
            net, history = prune_and_finetune(
                cfg, criterion, ratio, parent, datamodule, tu.epochs, tu.seed
            )
            parameters = count_parameters(net)
            trial.set_user_attr("parameters", parameters)
            val_acc = history[-1]["val_acc"]
            metrics = {"val_acc": val_acc, "parameters": parameters}
            if pareto:
                metrics["latency_ms"] = latency_ms(net, cfg.augment.image_size)
            mlflow.log_params({"ratio": ratio})
            mlflow.log_metrics(metrics)
        print(
            f"prune: {criterion} trial {trial.number}: ratio {ratio:.3f}, {parameters:,} "
            "parameters, "
            f"val acc {val_acc:.3f}"
        )
        return (val_acc, metrics["latency_ms"]) if pareto else val_acc

    done = len([t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE])
    if done < tu.trials:
        study.optimize(objective, n_trials=tu.trials - done)
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    table = pd.DataFrame(
        [
            {
                "trial": t.number,
                "ratio": t.params["ratio"],
                "parameters": t.user_attrs["parameters"],
                "val_acc": t.values[0],
                **({"latency_ms": t.values[1]} if pareto else {}),
                "within_budget": t.user_attrs["parameters"] <= budget,
            }
            for t in complete
        ]
    )
    candidates = study.best_trials if pareto else complete
    feasible = [t for t in candidates if t.user_attrs["parameters"] <= budget]
    if not feasible:
        raise InputError(
            f"tune: no {criterion} trial within the budget of {budget:,} parameters; "
            f"raise tune.ratio_max (now {tu.ratio_max})"
        )
    best = max(feasible, key=lambda t: (t.values[0], -t.user_attrs["parameters"]))
    table["chosen"] = table.trial == best.number
    return float(best.params["ratio"]), table


def run(cfg: Config) -> None:
    """Every configured criterion, each under its own parent MLflow run."""
    check_splitters(cfg)
    check_train(cfg)
    check_pruning(cfg)
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    method = Artifacts.of(cfg).require_picked_method()
    for criterion in cfg.prune.criteria:
        with tracking.stage_run(
            f"prune {criterion}",
            {"profile": cfg.profile, "criterion": criterion, "method": method},
            {"criterion": criterion, "method": method},
        ):
            run_criterion(cfg, criterion, method)


def run_criterion(cfg: Config, criterion: str, method: str) -> None:
    unpruned, _ = load_model_file(Artifacts.of(cfg).require_parent(method, 0))
    budget = round(cfg.tune.param_budget_fraction * count_parameters(unpruned))
    reports = Artifacts.of(cfg).reports / "prune"
    reports.mkdir(parents=True, exist_ok=True)
    if cfg.prune.ratio is None:
        ratio, trials = tune_ratio(cfg, criterion, method, budget)
        trials.to_csv(reports / f"{criterion}_tuning.csv", index=False, float_format="%.5f")
        plot_tuning(
            trials,
            budget,
            f"{criterion}: Optuna trials on fold 0 (validation)",
            reports / f"{criterion}_tuning.png",
        )
        mlflow.log_artifact(str(reports / f"{criterion}_tuning.csv"))
        mlflow.log_artifact(str(reports / f"{criterion}_tuning.png"))
        source = "optuna"
    else:
        ratio, source = cfg.prune.ratio, "config"
        columns = ["trial", "ratio", "parameters", "val_acc", "within_budget", "chosen"]
        pd.DataFrame(columns=columns).to_csv(reports / f"{criterion}_tuning.csv", index=False)
        plot_tuning(
            pd.DataFrame(columns=columns),
            budget,
            f"{criterion}: ratio {ratio} fixed by prune.ratio (no tuning)",
            reports / f"{criterion}_tuning.png",
        )
    mlflow.log_params({"ratio": ratio, "ratio_source": source, "param_budget": budget})
    print(f"prune: {criterion}: ratio {ratio:.3f} ({source}); budget {budget:,} parameters")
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
                save_model_file(out / f"fold{fold}.pt", net, meta.replace(persistence=rule))
                pd.DataFrame(history).to_csv(out / f"fold{fold}_history.csv", index=False)
                for row in history:
                    mlflow.log_metrics(
                        {k: v for k, v in row.items() if k != "epoch"}, step=int(row["epoch"])
                    )
                last = history[-1]
                summary: dict[str, Any] = {
                    "fold": fold,
                    "parameters": count_parameters(net),
                    "persistence": rule,
                    "val_acc": last["val_acc"],
                    "test_acc": last["test_acc"],
                    "test_f1": last["test_f1"],
                }
                mlflow.log_metrics(
                    {"parameters": summary["parameters"], "last_val_acc": summary["val_acc"]}
                )
                folds.append(summary)
                print(
                    f"prune: {criterion} fold {fold}: {summary['parameters']:,} parameters, "
                    f"val acc {summary['val_acc']:.3f}, test acc {summary['test_acc']:.3f}; "
                    "detector rule "
                    f"{rule['k']} of {rule['n']} windows"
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
                },
                indent=2,
            )
            + "\n",
        )
