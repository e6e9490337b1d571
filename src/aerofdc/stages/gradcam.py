"""The gradcam stage: Grad-CAM of the best pruned net and its unpruned parent on fold-0 test
windows of every fault class, scored against the injected fault region (aerofdc.explain.gradcam).

Reads reports/best_model.json (written by evaluate), the two model files it names, the SDI
store and the folds. Writes:
- reports/gradcam/<class>.png: one window per class, the paper's Figs. 7-8 for both nets (the
  SDI and its inflated image with the fault outlined, each layer's CAM, the last layer's CAM
  folded back onto the 15 x 31 SDI), and reports/gradcam/relevance.png (scores per layer);
- reports/gradcam_scores.csv and .md: relevance mass, pointing game and the share of the map
  on the faulty sensor rows, per net x layer x class, beside a uniform map's scores;
- reports/gradcam_sensors.csv: the CAM's share per SDI row (sensor), per net x layer x class;
- reports/gradcam_metrics.json: DVC metrics (all fault classes) of the last layer and of the
  deepest layer whose map resolves one sensor row (`gradcam.resolving_layer`).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import mlflow
import numpy as np
import pandas as pd
import torch

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data.augment import index_map, to_images
from aerofdc.data.datamodule import read_folds, read_store
from aerofdc.data.faults import CLASS_NAMES
from aerofdc.data.folds import windows
from aerofdc.data.sdi import fault_region
from aerofdc.errors import InputError
from aerofdc.explain.gradcam import check_gradcam, region_image, resolving_layer
from aerofdc.explain.relevance import (
    ALL,
    example_window,
    explain_net,
    metrics,
    pick_windows,
    sensor_shares,
    summarise,
)
from aerofdc.io import write_text
from aerofdc.nets.modelfile import load_model_file
from aerofdc.report.gradcam import markdown
from aerofdc.report.gradcam_figures import plot_gradcam, plot_relevance

log = logging.getLogger(__name__)


def run(cfg: Config) -> None:
    check_gradcam(cfg)
    gc = cfg.gradcam
    art = Artifacts.of(cfg)
    best = art.require_best()
    nets = {
        "unpruned": load_model_file(Path(best["parent"])),
        "pruned": load_model_file(Path(best["pruned"])),
    }
    model_meta = nets["pruned"][1]
    if model_meta.splitter is None or model_meta.fold is None:  # prune's files name both
        raise InputError(
            f"{best['pruned']}: names no splitter or fold (not a file of the prune stage); "
            "rerun prune"
        )
    sdi, labels = read_store(art.sdi)
    meta = pd.read_parquet(art.sdi / "meta.parquet")
    table = read_folds(art.folds, len(labels))
    test = windows(table, model_meta.splitter, model_meta.fold, "test")
    chosen = pick_windows(test, labels, meta, gc.windows_per_class, gc.seed)
    if len(chosen) == 0:
        raise InputError(f"{art.folds}: fold {model_meta.fold} has no faulty test window")
    x, y = np.asarray(sdi[chosen]), labels[chosen]
    regions = np.stack([fault_region(meta.iloc[w]) for w in chosen])
    layers, last = list(gc.layers), gc.layers[-1]
    resolving = resolving_layer(layers)
    out = art.gradcam_dir
    out.mkdir(parents=True, exist_ok=True)
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    with tracking.stage_run(
        "gradcam",
        {
            "profile": cfg.profile,
            "gradcam": vars(gc) | {"layers": str(layers)},
            "pruned": best["pruned"],
            "parent": best["parent"],
        },
    ):
        cams, grids, scored = {}, {}, []
        for name, (net, net_meta) in nets.items():
            cams[name], grids[name], rows = explain_net(
                net, net_meta, x, y, regions, layers, gc.method, gc.target
            )
            scored.append(rows.assign(net=name))
            log.info(
                "%s: %d windows x %d layers (%s, target %s)",
                *(name, len(chosen), len(layers), gc.method, gc.target),
            )
        per_window = pd.concat(scored, ignore_index=True)
        summary = summarise(per_window)
        index = index_map(model_meta.augment_method, model_meta.image_size)
        images = to_images(torch.from_numpy(x), torch.from_numpy(index), 0.0, 1.0)[:, 0].numpy()
        for cls in range(1, len(CLASS_NAMES)):
            members = np.flatnonzero(y == cls)
            if len(members) == 0:
                continue
            i = members[example_window(chosen[members], meta)]
            w = meta.iloc[chosen[i]]
            plot_gradcam(
                x[i],
                images[i],
                regions[i],
                region_image(regions[i], index),
                {n: (cams[n][:, i], grids[n][-1, i]) for n in nets},
                layers,
                f"{CLASS_NAMES[cls]}: {w.flight}, t_end {w.t_end:.0f} s, fold {model_meta.fold} "
                "test "
                f"window; {gc.method} of class {gc.target}",
                out / f"{cls}_{CLASS_NAMES[cls].replace(' ', '_')}.png",
            )
        plot_relevance(summary[summary["class"] == ALL], out / "relevance.png")
        header = (
            f"Grad-CAM ({gc.method}, target: {gc.target}) of {best['pruned']} and its unpruned "
            "parent "
            f"{best['parent']} on {len(chosen)} fold-{model_meta.fold} test windows "
            f"(up to {gc.windows_per_class} per fault class), profile {cfg.profile}. Empty maps "
            f"(all zero) are left out of the means and counted."
        )
        summary.to_csv(art.report("gradcam", "scores"), index=False, float_format="%.4f")
        write_text(art.report("gradcam", "markdown"), markdown(summary, header, last, resolving))
        sensors = sensor_shares(grids, y, layers)
        sensors.to_csv(art.report("gradcam", "sensors"), index=False, float_format="%.4f")
        m = metrics(summary, last, resolving)
        write_text(
            art.report("gradcam", "metrics"), json.dumps(m, indent=2, allow_nan=False) + "\n"
        )
        mlflow.log_metrics(tracking.metric_values(m))
        for path in art.reports_of("gradcam"):
            mlflow.log_artifact(str(path))
        mlflow.log_artifacts(str(out), "gradcam")
    for r in summary[(summary["class"] == ALL) & (summary.layer == last)].itertuples():
        log.info(
            "%s, layer %d: relevance mass %.3f (uniform %.3f), pointing %.3f, %d empty maps of %d",
            *(r.net, last, r.relevance_mass, r.uniform, r.pointing, r.empty_maps, r.windows),
        )
