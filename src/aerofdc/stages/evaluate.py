"""The evaluate stage: every fold's unpruned net and its pruned children (each criterion's budget
net, and its near net where prune found one) on the fold's test part, Table 5, DVC metrics,
MLflow (and the registry entry of the best pruned net of the kind `evaluate.register` names).

Writes reports/pruning.csv and .md (Table 5 per criterion), reports/pruning_folds.csv (one row
per net and fold), reports/per_class.csv, reports/metrics.json, reports/best_model.json (the
files Grad-CAM and `detect` use by default), reports/confusion/*.png,
reports/predictions/<net>.csv (the first fold's test windows, `actual,predicted` class names:
DVC's confusion template) and reports/feature_maps.png.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import mlflow
import numpy as np
import pandas as pd
import torch

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import PRUNED_NETS, Config
from aerofdc.data.datamodule import read_folds, read_store
from aerofdc.data.folds import check_splitters, windows
from aerofdc.errors import InputError
from aerofdc.io import atomic_dir, write_text
from aerofdc.nets.evaluate import first_conv_maps, net_row
from aerofdc.nets.latency import latencies
from aerofdc.nets.modelfile import load_model_file
from aerofdc.nets.table5 import best_net, table5, table5_metrics
from aerofdc.pruning.prune import check_pruning
from aerofdc.registry import register
from aerofdc.report.evaluation_figures import plot_confusion, plot_feature_maps
from aerofdc.report.figure import save_figure
from aerofdc.report.pareto import pareto_figure, pareto_table
from aerofdc.report.pruning import table5_markdown

log = logging.getLogger(__name__)


def run(cfg: Config) -> None:
    check_splitters(cfg)
    check_pruning(cfg)
    if cfg.evaluate.threads:
        torch.set_num_threads(cfg.evaluate.threads)
    threads = torch.get_num_threads()
    art = Artifacts.of(cfg)
    method = art.require_picked_method()
    sdi, labels = read_store(art.sdi)
    table = read_folds(art.folds, len(labels))
    size = cfg.augment.image_size
    art.confusion_dir.mkdir(parents=True, exist_ok=True)
    rows, per_class, predictions = [], [], {}
    summaries = {c: art.read_pruned_summary(c) for c in cfg.prune.criteria}
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    with tracking.stage_run(
        f"evaluate {method}", {"profile": cfg.profile, "method": method, "threads": threads}
    ):
        for fold in cfg.folds_to_run():
            test = windows(table, cfg.cv.splitter, fold, "test")
            x, y = np.asarray(sdi[test]), labels[test]
            parent = art.require_parent(method, fold)
            before, bmeta = load_model_file(parent)
            brow, bscores, bpairs = net_row("unpruned", before, bmeta, parent, x, y, size)
            per_class.append(bscores["per_class"].assign(net="unpruned", fold=fold))
            if fold == cfg.folds_to_run()[0]:
                predictions["unpruned"] = bpairs
                plot_confusion(
                    bscores["confusion"],
                    f"unpruned {method}, fold {fold} test part",
                    art.confusion("unpruned"),
                )
            for criterion, kind in _pruned_nets(summaries):
                name = criterion if kind == "budget" else f"{criterion}_{kind}"
                path = art.require_pruned(criterion, fold, kind)
                after, ameta = load_model_file(path)
                arow, ascores, apairs = net_row(name, after, ameta, path, x, y, size)
                blat, alat = latencies(cfg.evaluate, before, after, size)
                summary = summaries[criterion]
                folds_of = summary["folds"] if kind == "budget" else summary["near"]["folds"]
                val_acc = next(f["val_acc"] for f in folds_of if f["fold"] == fold)
                common = {"criterion": criterion, "pruned": kind, "fold": fold}
                common |= {"threads": threads, "test_windows": len(test)}
                rows.append({**common, "stage": "before", **brow, **blat})
                after_row = {"stage": "after", **arow, **alat, "ratio": ameta.ratio}
                rows.append({**common, **after_row, "val_acc": val_acc})
                per_class.append(ascores["per_class"].assign(net=name, fold=fold))
                if fold == cfg.folds_to_run()[0]:
                    predictions[name] = apairs
                    title = f"{name}-pruned {method}, fold {fold} test part"
                    plot_confusion(ascores["confusion"], title, art.confusion(name))
                log.info(
                    f"fold {fold} {name}: accuracy {brow['accuracy']:.3f} -> "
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
        folds.to_csv(art.report("evaluate", "folds"), index=False, float_format="%.6g")
        t5.to_csv(art.report("evaluate", "table5"), index=False, float_format="%.6g")
        write_text(art.report("evaluate", "markdown"), table5_markdown(t5, header))
        front = pareto_table(summaries)
        write_text(art.report("evaluate", "pareto"), front.to_csv(index=False, float_format="%.5f"))
        save_figure(pareto_figure(front, summaries), art.report("evaluate", "pareto_figure"))
        per_class_table = pd.concat(per_class)
        per_class_table.to_csv(
            art.report("evaluate", "per_class"), index=False, float_format="%.4f"
        )
        with atomic_dir(art.predictions_dir) as tmp:
            for net, pairs in predictions.items():
                pairs.to_csv(tmp / art.predictions(net).name, index=False)
        best, kind = best_net(folds, cfg.evaluate.register)
        metrics = table5_metrics(folds, best, kind)
        write_text(art.report("evaluate", "metrics"), json.dumps(metrics, indent=2) + "\n")
        mlflow.log_metrics(tracking.metric_values(metrics))
        for net, values in metrics.items():
            if isinstance(values, dict):  # a run per net: the UI's runs table lines them up
                with tracking.child_run(f"evaluate {net}", {"net": net, "method": method}):
                    mlflow.log_metrics(tracking.metric_values(values))
        best_file = art.require_pruned(best, cfg.folds_to_run()[0], kind)
        # the version stays out of best_model.json: it counts this MLflow store's registrations,
        # not anything the pipeline's inputs decide, and the stages after evaluate read the file
        version = register(best_file, cfg.evaluate.registered_model, cfg.evaluate.alias)
        log.info(f"{best_file}: {cfg.evaluate.registered_model} version {version}")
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
                    "net": kind,
                    "pruned": str(best_file),
                    "parent": best_meta.parent,
                    "registered_model": cfg.evaluate.registered_model,
                    "alias": cfg.evaluate.alias,
                    "uri": f"models:/{cfg.evaluate.registered_model}@{cfg.evaluate.alias}",
                },
                indent=2,
            )
            + "\n",
        )
        first_test = windows(table, cfg.cv.splitter, cfg.folds_to_run()[0], "test")[0]
        _feature_maps(best_file, Path(best_meta.parent), np.asarray(sdi[first_test]), art)
        for path in (*art.reports_of("evaluate"), art.best_model):
            mlflow.log_artifact(str(path))
        mlflow.log_artifacts(str(art.confusion_dir), "confusion")
    log.info("\n%s", table5_markdown(t5, header))
    log.info(
        f"best pruned net: {best}'s {kind} net (registered as "
        f"{cfg.evaluate.registered_model}@{cfg.evaluate.alias}, "
        f"version {version})"
    )


def _pruned_nets(summaries: dict[str, dict[str, Any]]) -> list[tuple[str, str]]:
    """(criterion, kind) of every pruned net prune kept: each criterion's budget net, and its near
    net where its search found one (a search that found none leaves `near` without folds)."""
    return [
        (c, k)
        for c, s in summaries.items()
        for k in PRUNED_NETS
        if k == "budget" or (s["near"] or {}).get("folds")
    ]


def _feature_maps(pruned: Path, parent: Path, sdi: np.ndarray, art: Artifacts) -> None:
    """The first conv layer's maps of one test SDI in the parent and in its pruned child."""
    image, before = first_conv_maps(*load_model_file(parent), sdi)
    _, after = first_conv_maps(*load_model_file(pruned), sdi)
    title = f"first conv layer's feature maps for one test SDI ({pruned.parent.name} pruning)"
    plot_feature_maps(image, before, after, title, art.report("evaluate", "feature_maps"))
