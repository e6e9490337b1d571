"""Fine-tune VGG16-FDC on one augmentation method x cross-validation fold, resumably.

A fold's directory (models/finetune/<method>/fold<k>/, artifacts.FOLD_FILES) holds
`last.ckpt` (Lightning's, after the latest epoch, with the history and the fingerprint of
aerofdc.nets.checkpoint: an interrupted fold resumes from it only when that matches),
`history.csv` (one row per epoch), `model.pt` (the last epoch's net, what later stages use),
`summary.json` (the fold's numbers, Table 4's accuracy among them) and `curves.png`.

Under DDP (`train.strategy`, `.devices`, `.num_nodes`) every rank runs this whole stage, and
rank 0 alone writes the fold's files and logs to MLflow (docs/scaling.md).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
from statistics import fmean
from typing import Any

import lightning as L
import mlflow
import pandas as pd
import torch

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data.datamodule import datamodule_for
from aerofdc.data.faults import majority_rate
from aerofdc.errors import InputError
from aerofdc.io import write_text
from aerofdc.nets.checkpoint import fingerprint, input_files, resumable, training_config
from aerofdc.nets.model import count_parameters, init_weights, vgg16_fdc_of
from aerofdc.nets.modelfile import ModelMeta, save_model_file
from aerofdc.nets.train import (
    EpochEnd,
    FdcModule,
    check_training,
    ddp_rank,
    make_trainer,
    table4_accuracy,
)
from aerofdc.report.training_figures import plot_training_curves

log = logging.getLogger(__name__)


def finetune_fold(cfg: Config, method: str, fold: int, chief: bool = True) -> dict[str, Any] | None:
    """Train (or resume) one fold; returns its summary. Call inside a parent MLflow run. A DDP
    rank other than 0 (`chief` false) trains beside rank 0, writes and logs nothing: None."""
    art = Artifacts.of(cfg)
    out = art.finetuned(method, fold)
    out.mkdir(parents=True, exist_ok=True)
    checkpoint = art.fold_file(method, fold, "checkpoint")
    for path in input_files(cfg, method):
        if not path.is_file():
            raise InputError(f"{path}: missing; run the stages before finetune (dvc repro)")
    splitter, t = cfg.cv.splitter, cfg.train
    datamodule = datamodule_for(cfg, method, fold)
    expected = fingerprint(cfg, method, fold)
    resumed = resumable(checkpoint, expected, chief)
    L.seed_everything(t.seed + fold, verbose=False)
    net = vgg16_fdc_of(cfg.model)
    weights = resumed["weights"] if resumed else init_weights(net, cfg.model.weights)
    module = FdcModule(net, dataclasses.replace(t, seed=t.seed + fold))
    tags = {
        "method": method,
        "fold": str(fold),
        "splitter": splitter,
        "weights": weights,
        "profile": cfg.profile,
    }
    name = f"finetune {method} fold {fold}"
    with tracking.child_run(name, tags) if chief else contextlib.nullcontext() as run:
        if chief:
            mlflow.log_params(tracking.flatten(training_config(cfg, method, fold)))
        logged = 0

        def on_epoch(history: list[dict[str, float]]) -> None:  # rank 0's EpochEnd only
            nonlocal logged  # a resumed fold replays its earlier epochs into the new run
            for row in history[logged:]:
                mlflow.log_metrics(
                    {k: v for k, v in row.items() if k != "epoch"}, step=int(row["epoch"])
                )
            logged = len(history)
            write_text(
                art.fold_file(method, fold, "history"), pd.DataFrame(history).to_csv(index=False)
            )

        trainer = make_trainer(
            t,
            cfg.runtime,
            callbacks=[
                EpochEnd(checkpoint, on_epoch, {"fingerprint": expected, "weights": weights})
            ],
            root=out,
            distributed=True,
        )
        if resumed and chief:
            log.info(f"{method} fold {fold}: resuming from {checkpoint}")
        trainer.fit(
            module,
            datamodule=datamodule,
            ckpt_path=checkpoint if resumed else None,
            weights_only=True,
        )
        history = module.history
        if len(history) != t.epochs:
            raise RuntimeError(
                f"finetune: {method} fold {fold}: {len(history)} of {t.epochs} epochs in the "
                "history"
            )
        if run is None:  # not rank 0
            return None
        last = history[-1]
        summary: dict[str, Any] = {
            "method": method,
            "fold": fold,
            "splitter": splitter,
            "epochs": t.epochs,
            "weights": weights,
            "table4_test_acc": table4_accuracy(history),
            "val_acc": last["val_acc"],
            "val_f1": last["val_f1"],
            "test_acc": last["test_acc"],
            "test_f1": last["test_f1"],
            "test_majority_rate": majority_rate(datamodule.labels[datamodule.windows["test"]]),
            "train_windows": len(datamodule.windows["train"]),
            "val_windows": len(datamodule.windows["val"]),
            "test_windows": len(datamodule.windows["test"]),
            "parameters": count_parameters(net),
        }
        save_model_file(
            art.fold_file(method, fold, "model"),
            module.net,
            ModelMeta.of(cfg, method, weights=weights, splitter=splitter, fold=fold),
        )
        write_text(art.fold_file(method, fold, "summary"), json.dumps(summary, indent=2) + "\n")
        plot_training_curves(
            pd.DataFrame(history),
            f"{method}, fold {fold} ({splitter} folds, {weights} init)",
            art.fold_file(method, fold, "curves"),
        )
        # the last epoch's numbers under their own names: the per-epoch series keep their steps
        mlflow.log_metrics(
            {
                "table4_test_acc": summary["table4_test_acc"],
                "parameters": summary["parameters"],
                "test_majority_rate": summary["test_majority_rate"],
                **{f"last_{k}": summary[k] for k in ("val_acc", "val_f1", "test_acc", "test_f1")},
            }
        )
        for part in ("summary", "history", "curves"):
            mlflow.log_artifact(str(art.fold_file(method, fold, part)))
    return summary


def run(cfg: Config) -> list[dict[str, Any]]:
    """Every configured method x fold, under one parent MLflow run."""
    check_training(cfg)
    if cfg.runtime.threads:
        torch.set_num_threads(cfg.runtime.threads)
    if ddp_rank(cfg.train, cfg.runtime) != 0:
        for method in cfg.augment.methods:
            for fold in cfg.folds_to_run():
                finetune_fold(cfg, method, fold, chief=False)
        return []
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    summaries = []
    folds = ",".join(map(str, cfg.folds_to_run()))
    with tracking.stage_run(
        f"finetune {','.join(cfg.augment.methods)} fold {folds}",
        {
            "profile": cfg.profile,
            "methods": ",".join(cfg.augment.methods),
            "folds": folds,
        },
    ):
        for method in cfg.augment.methods:
            for fold in cfg.folds_to_run():
                s = finetune_fold(cfg, method, fold)
                assert s is not None  # rank 0's
                log.info(
                    f"{method} fold {fold}: Table 4 test acc {s['table4_test_acc']:.3f}, "
                    f"last epoch test acc {s['test_acc']:.3f}, macro-F1 {s['test_f1']:.3f} "
                    f"(majority class {s['test_majority_rate']:.3f}), val acc {s['val_acc']:.3f}"
                )
                summaries.append(s)
        # the run's own metrics: what a sweep's compare view lines its members up by
        for key in ("table4_test_acc", "val_acc", "test_f1"):
            mlflow.log_metric(f"mean_{key}", fmean(s[key] for s in summaries))
    return summaries
