"""The evaluate stage: every fold's unpruned net and its pruned children on the fold's test
part, Table 5, DVC metrics, MLflow (and the registry entry of the best pruned net).

Writes reports/pruning.csv and .md (Table 5 per criterion), reports/pruning_folds.csv (one row
per net and fold), reports/per_class.csv, reports/metrics.json, reports/best_model.json (the
files Grad-CAM and `detect` use by default), reports/confusion/*.png,
reports/predictions/<net>.csv (the first fold's test windows, `actual,predicted` class names:
DVC's confusion template) and reports/feature_maps.png.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import mlflow
import numpy as np
import pandas as pd
import torch
from torch import nn

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data.datamodule import read_folds, read_store
from aerofdc.data.faults import CLASS_NAMES
from aerofdc.data.folds import check_splitters, windows
from aerofdc.errors import InputError
from aerofdc.io import atomic_dir, write_text
from aerofdc.nets.evaluate import (
    footprint,
    onnx_latency,
    paired_latency,
    predict,
    scores,
    table5,
    table5_markdown,
)
from aerofdc.nets.model import conv_blocks, features_of
from aerofdc.nets.modelfile import ModelMeta, load_model_file, net_input
from aerofdc.pruning.prune import check_pruning
from aerofdc.registry import register
from aerofdc.report.evaluation_figures import plot_confusion, plot_feature_maps


def _pruned_file(cfg: Config, criterion: str, fold: int) -> Path:
    path = Artifacts.of(cfg).pruned_model(criterion, fold)
    if not path.is_file():
        raise InputError(f"{path}: missing; run prune for {criterion} first")
    return path


def _net_row(
    name: str,
    net: nn.Module,
    meta: ModelMeta,
    path: Path,
    sdi: np.ndarray,
    labels: np.ndarray,
    size: int,
) -> tuple[dict[str, Any], dict[str, Any], pd.DataFrame]:
    predicted = predict(net, meta, sdi).argmax(1)
    s = scores(labels, predicted)
    names = np.asarray(CLASS_NAMES)
    pairs = pd.DataFrame({"actual": names[labels], "predicted": names[predicted]})
    return (
        {
            "net": name,
            "accuracy": s["accuracy"],
            "macro_f1": s["macro_f1"],
            **footprint(net, path, size),
        },
        s,
        pairs,
    )


def _latencies(
    cfg: Config, before: nn.Module, after: nn.Module, size: int
) -> tuple[dict[str, float], dict[str, float]]:
    ev = cfg.evaluate
    b: dict[str, float] = {}
    a: dict[str, float] = {}
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    for device in devices:
        for s in dict.fromkeys([size, *ev.latency_sizes]):
            suffix = (
                ""
                if (s == size and device == "cpu")
                else f"_{s}"
                if device == "cpu"
                else f"_{device}_{s}"
            )
            b[f"latency_ms{suffix}"], a[f"latency_ms{suffix}"] = paired_latency(
                before, after, s, ev.latency_runs, ev.latency_warmup, device=device
            )
    before.cpu(), after.cpu()
    if ev.onnx:
        a["onnx_latency_ms"] = onnx_latency(after, size, ev.latency_runs, ev.latency_warmup)
    return b, a


def run(cfg: Config) -> None:
    check_splitters(cfg)
    check_pruning(cfg)
    if cfg.evaluate.threads:
        torch.set_num_threads(cfg.evaluate.threads)
    threads = torch.get_num_threads()
    art = Artifacts.of(cfg)
    method = art.require_picked_method()
    reports = art.reports
    sdi, labels = read_store(art.sdi)
    table = read_folds(art.folds, len(labels))
    size = cfg.augment.image_size
    (reports / "confusion").mkdir(parents=True, exist_ok=True)
    rows, per_class, predictions = [], [], {}
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    with tracking.stage_run(
        f"evaluate {method}", {"profile": cfg.profile, "method": method, "threads": threads}
    ):
        for fold in cfg.folds_to_run():
            test = windows(table, cfg.cv.splitter, fold, "test")
            x, y = np.asarray(sdi[test]), labels[test]
            parent = Artifacts.of(cfg).require_parent(method, fold)
            before, bmeta = load_model_file(parent)
            brow, bscores, bpairs = _net_row("unpruned", before, bmeta, parent, x, y, size)
            per_class.append(bscores["per_class"].assign(net="unpruned", fold=fold))
            if fold == cfg.folds_to_run()[0]:
                predictions["unpruned"] = bpairs
                plot_confusion(
                    bscores["confusion"],
                    f"unpruned {method}, fold {fold} test part",
                    reports / "confusion" / "unpruned.png",
                )
            for criterion in cfg.prune.criteria:
                path = _pruned_file(cfg, criterion, fold)
                after, ameta = load_model_file(path)
                arow, ascores, apairs = _net_row(criterion, after, ameta, path, x, y, size)
                blat, alat = _latencies(cfg, before, after, size)
                summary = json.loads((path.parent / "summary.json").read_text())
                val_acc = next(f["val_acc"] for f in summary["folds"] if f["fold"] == fold)
                common = {
                    "criterion": criterion,
                    "fold": fold,
                    "threads": threads,
                    "test_windows": len(test),
                }
                rows.append({**common, "stage": "before", **brow, **blat})
                rows.append(
                    {
                        **common,
                        "stage": "after",
                        **arow,
                        **alat,
                        "ratio": ameta.ratio,
                        "val_acc": val_acc,
                    }
                )
                per_class.append(ascores["per_class"].assign(net=criterion, fold=fold))
                if fold == cfg.folds_to_run()[0]:
                    predictions[criterion] = apairs
                    plot_confusion(
                        ascores["confusion"],
                        f"{criterion}-pruned {method}, fold {fold} test part",
                        reports / "confusion" / f"{criterion}.png",
                    )
                print(
                    f"evaluate: fold {fold} {criterion}: accuracy {brow['accuracy']:.3f} -> "
                    f"{arow['accuracy']:.3f}, "
                    f"{brow['parameters']:,} -> {arow['parameters']:,} parameters, "
                    f"{blat['latency_ms']:.2f} -> {alat['latency_ms']:.2f} ms ({threads} threads)"
                )
        folds = pd.DataFrame(rows)
        t5 = table5(folds)
        header = (
            f"Profile {cfg.profile}, method {method}, {cfg.cv.splitter} folds "
            f"{cfg.folds_to_run()}, "
            f"{size}x{size} input; latency: CPU, batch 1, median of {cfg.evaluate.latency_runs} "
            "runs after "
            f"{cfg.evaluate.latency_warmup} warm-up, {threads} threads, before/after measured "
            "alternately "
            f"in one process."
        )
        folds.to_csv(reports / "pruning_folds.csv", index=False, float_format="%.6g")
        t5.to_csv(reports / "pruning.csv", index=False, float_format="%.6g")
        write_text(reports / "pruning.md", table5_markdown(t5, header))
        pd.concat(per_class).to_csv(reports / "per_class.csv", index=False, float_format="%.4f")
        with atomic_dir(art.predictions_dir) as tmp:
            for net, pairs in predictions.items():
                pairs.to_csv(tmp / art.predictions(net).name, index=False)
        best = _best(folds)
        metrics = _metrics(folds, best)
        write_text(reports / "metrics.json", json.dumps(metrics, indent=2) + "\n")
        mlflow.log_metrics(tracking.metric_values(metrics))
        for net, values in metrics.items():
            if isinstance(values, dict):  # a run per net: the UI's runs table lines them up
                with tracking.child_run(f"evaluate {net}", {"net": net, "method": method}):
                    mlflow.log_metrics(tracking.metric_values(values))
        best_file = _pruned_file(cfg, best, cfg.folds_to_run()[0])
        version = register(best_file, cfg.evaluate.registered_model, cfg.evaluate.alias)
        _, best_meta = load_model_file(best_file)
        if best_meta.parent is None:  # prune's files name their parent
            raise InputError(
                f"{best_file}: names no parent model file (not a file of the prune stage); "
                "rerun prune"
            )
        write_text(
            art.best_model,
            json.dumps(
                {
                    "criterion": best,
                    "pruned": str(best_file),
                    "parent": best_meta.parent,
                    "registered_model": cfg.evaluate.registered_model,
                    "alias": cfg.evaluate.alias,
                    "version": version,
                    "uri": f"models:/{cfg.evaluate.registered_model}@{cfg.evaluate.alias}",
                },
                indent=2,
            )
            + "\n",
        )
        _feature_maps(
            best_file,
            Path(best_meta.parent),
            np.asarray(sdi[windows(table, cfg.cv.splitter, cfg.folds_to_run()[0], "test")[0]]),
            reports / "feature_maps.png",
        )
        for name in (
            "pruning.csv",
            "pruning.md",
            "pruning_folds.csv",
            "per_class.csv",
            "metrics.json",
            "best_model.json",
            "feature_maps.png",
        ):
            mlflow.log_artifact(str(reports / name))
        mlflow.log_artifacts(str(reports / "confusion"), "confusion")
    print(table5_markdown(t5, header))
    print(
        f"evaluate: best pruned net: {best} (registered as "
        f"{cfg.evaluate.registered_model}@{cfg.evaluate.alias}, "
        f"version {version})"
    )


def _best(folds: pd.DataFrame) -> str:
    """Highest mean validation accuracy over folds, then lowest latency (never test accuracy)."""
    after = (
        folds[folds.stage == "after"]
        .groupby("criterion", sort=False)[["val_acc", "latency_ms"]]
        .mean()
    )
    return str(after.assign(neg=-after.val_acc).sort_values(["neg", "latency_ms"]).index[0])


def _metrics(folds: pd.DataFrame, best: str) -> dict[str, Any]:
    out: dict[str, Any] = {"best_criterion": best}
    unpruned = folds[folds.stage == "before"].drop_duplicates("fold")
    before = folds[folds.stage == "before"]  # latency measured beside each pruned net
    out["unpruned"] = {
        "accuracy": unpruned.accuracy.mean(),
        "macro_f1": unpruned.macro_f1.mean(),
        "parameters": int(unpruned.parameters.iloc[0]),
        "latency_ms": before.latency_ms.mean(),
        "size_mb": before.size_mb.mean(),
    }
    for criterion, part in folds[folds.stage == "after"].groupby("criterion", sort=False):
        out[criterion] = {
            "accuracy": part.accuracy.mean(),
            "macro_f1": part.macro_f1.mean(),
            "parameters": int(part.parameters.mean()),
            "latency_ms": part.latency_ms.mean(),
            "size_mb": part.size_mb.mean(),
            "ratio": part.ratio.iloc[0],
        }
    return out


@torch.inference_mode()
def _feature_maps(pruned: Path, parent: Path, sdi: np.ndarray, path: Path) -> None:
    maps = []
    for file in (parent, pruned):
        net, meta = load_model_file(file)
        image = net_input(sdi[None], meta)
        features = features_of(net)
        first = list(features).index(conv_blocks(net)[0]) + 1  # through its BN in vgg16_bn
        maps.append(torch.relu(features[:first](image))[0].numpy())
    plot_feature_maps(
        image[0, 0].numpy(),
        maps[0],
        maps[1],
        f"first conv layer's feature maps for one test SDI ({pruned.parent.name} pruning)",
        path,
    )
