"""Fine-tune VGG16-FDC on one augmentation method x cross-validation fold, resumably.

A fold's directory (models/finetune/<method>/fold<k>/) holds:
- `last.ckpt`: Lightning checkpoint after the latest epoch, with the per-epoch history and a
  fingerprint of everything that shapes training (config, SDI store, folds, index map);
- `history.csv`: one row per epoch (train/val/test loss, accuracy, macro-F1);
- `model.pt`: the last epoch's net as a model file (aerofdc.nets.modelfile), what later stages use;
- `summary.json`: the fold's numbers (the paper's Table 4 accuracy among them);
- `curves.png`: the training curves.
An interrupted fold resumes from `last.ckpt` with its history, but only when the fingerprint
matches; after a config change it starts afresh.

Under DDP (`train.strategy`, `train.devices`, `train.num_nodes`) every rank runs this whole
stage: Lightning's launcher re-runs the command line for ranks 1.., SLURM (srun, submitit) and
torchrun start every rank themselves; one design holds for all three. Rank 0 alone writes the
fold's files and logs to MLflow; the other ranks train beside it and open no MLflow run.
ddp_spawn was measured and left out: it starts fresh workers for every fit (one smoke fold
here: 104 s against ddp's 77 s, one process 47 s), runs EpochEnd in them, outside the MLflow
run (its closure cannot even be pickled), and hands no history back to the stage.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import time
from pathlib import Path
from statistics import fmean
from typing import Any

import lightning as L
import mlflow
import pandas as pd
import torch

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config, tracked
from aerofdc.data.datamodule import datamodule_for
from aerofdc.data.faults import CLASS_NAMES, N_CLASSES, majority_rate
from aerofdc.errors import InputError
from aerofdc.io import sha256_file, write_text
from aerofdc.nets.model import build_vgg16_fdc, count_parameters, init_weights
from aerofdc.nets.modelfile import ModelMeta, save_model_file
from aerofdc.nets.train import (
    EpochEnd,
    check_training,
    ddp_rank,
    fdc_module,
    make_trainer,
    read_checkpoint_extra,
    table4_accuracy,
)
from aerofdc.report.training_figures import plot_training_curves

log = logging.getLogger(__name__)


def input_files(cfg: Config, method: str) -> list[Path]:
    art = Artifacts.of(cfg)
    return [art.sdi / "sdi.npy", art.sdi / "labels.npy", art.folds, art.index_map(method)]


def training_config(cfg: Config, method: str, fold: int) -> dict[str, Any]:
    """Everything that shapes what a fold learns (logged to MLflow, fingerprinted); runtime-only
    settings (config.RUNTIME) may change on resume."""
    cv = tracked(cfg.cv, leaving_out=("folds", "fold"))
    return {
        "method": method,
        "fold": fold,
        "image_size": cfg.augment.image_size,
        "model": tracked(cfg.model),
        "train": tracked(cfg.train),
        "cv": cv,
    }


def fingerprint(cfg: Config, method: str, fold: int) -> str:
    h = hashlib.sha256(json.dumps(training_config(cfg, method, fold), sort_keys=True).encode())
    for path in input_files(cfg, method):
        h.update(sha256_file(path).encode() if path.is_file() else b"missing")
    return h.hexdigest()


def _resumable(checkpoint: Path, expected: str, chief: bool) -> dict[str, Any] | None:
    if not checkpoint.is_file():
        return None
    extra = read_checkpoint_extra(checkpoint)
    if extra and extra.get("fingerprint") == expected:
        return extra
    if chief:  # every DDP rank comes to the same answer; rank 0 says it and removes the file
        print(f"finetune: {checkpoint}: made with another config or data; this fold starts afresh")
        checkpoint.unlink(missing_ok=True)
    return None


def finetune_fold(cfg: Config, method: str, fold: int, chief: bool = True) -> dict[str, Any] | None:
    """Train (or resume) one fold; returns its summary. Call inside a parent MLflow run. A DDP
    rank other than 0 (`chief` false) trains beside rank 0, writes and logs nothing: None."""
    out = Artifacts.of(cfg).finetuned(method, fold)
    out.mkdir(parents=True, exist_ok=True)
    checkpoint = out / "last.ckpt"
    for path in input_files(cfg, method):
        if not path.is_file():
            raise InputError(f"{path}: missing; run the stages before finetune (dvc repro)")
    splitter, t = cfg.cv.splitter, cfg.train
    datamodule = datamodule_for(cfg, method, fold)
    expected = fingerprint(cfg, method, fold)
    resumed = _resumable(checkpoint, expected, chief)
    L.seed_everything(t.seed + fold, verbose=False)
    net = build_vgg16_fdc(N_CLASSES, cfg.model.width, cfg.model.arch, cfg.model.dropout)
    weights = resumed["weights"] if resumed else init_weights(net, cfg.model.weights)
    module = fdc_module(net, t, seed=t.seed + fold)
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
            write_text(out / "history.csv", pd.DataFrame(history).to_csv(index=False))

        trainer = make_trainer(
            t,
            callbacks=[
                EpochEnd(checkpoint, on_epoch, {"fingerprint": expected, "weights": weights})
            ],
            root=out,
            distributed=True,
        )
        if resumed and chief:
            print(f"finetune: {method} fold {fold}: resuming from {checkpoint}")
        started = time.perf_counter()
        trainer.fit(
            module,
            datamodule=datamodule,
            ckpt_path=checkpoint if resumed else None,
            weights_only=True,
        )
        seconds = time.perf_counter() - started
        history = module.history
        if len(history) != t.epochs:
            raise RuntimeError(
                f"finetune: {method} fold {fold}: {len(history)} of {t.epochs} epochs in the "
                "history"
            )
        if run is None:  # not rank 0
            return None
        last = history[-1]
        summary = {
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
            "seconds_this_run": round(seconds, 1),
            "mlflow_run_id": run.info.run_id,
        }
        save_model_file(
            out / "model.pt",
            module.net,
            ModelMeta(
                augment_method=method,
                image_size=cfg.augment.image_size,
                mean=cfg.model.mean,
                std=cfg.model.std,
                class_names=CLASS_NAMES,
                arch=cfg.model.arch,
                width=cfg.model.width,
                weights=weights,
                splitter=splitter,
                fold=fold,
            ),
        )
        write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
        plot_training_curves(
            pd.DataFrame(history),
            f"{method}, fold {fold} ({splitter} folds, {weights} init)",
            out / "curves.png",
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
        for name in ("summary.json", "history.csv", "curves.png"):
            mlflow.log_artifact(str(out / name))
    return summary


def run(cfg: Config) -> list[dict[str, Any]]:
    """Every configured method x fold, under one parent MLflow run."""
    check_training(cfg)
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    if ddp_rank(cfg.train) != 0:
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
                print(
                    f"finetune: {method} fold {fold}: Table 4 test acc {s['table4_test_acc']:.3f}, "
                    f"last epoch test acc {s['test_acc']:.3f}, macro-F1 {s['test_f1']:.3f} "
                    f"(majority class {s['test_majority_rate']:.3f}), val acc {s['val_acc']:.3f}"
                )
                summaries.append(s)
        # the run's own metrics: what a sweep's compare view lines its members up by
        for key in ("table4_test_acc", "val_acc", "test_f1"):
            mlflow.log_metric(f"mean_{key}", fmean(s[key] for s in summaries))
    return summaries
