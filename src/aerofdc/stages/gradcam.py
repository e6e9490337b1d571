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
from aerofdc.data import signals
from aerofdc.data.augment import index_map, to_images
from aerofdc.data.datamodule import read_folds, read_store
from aerofdc.data.faults import CLASS_NAMES
from aerofdc.data.folds import windows
from aerofdc.data.sdi import fault_region
from aerofdc.errors import InputError
from aerofdc.explain.gradcam import (
    back_project,
    layer_cams,
    pointing_hit,
    region_image,
    relevance_mass,
    resolving_layer,
)
from aerofdc.io import write_text
from aerofdc.nets.modelfile import ModelMeta, load_model_file, net_input
from aerofdc.report.gradcam_figures import plot_gradcam, plot_relevance

ALL = "all faults"


def read_best(art: Artifacts) -> dict[str, Any]:
    path = art.require(art.best_model, "evaluate")
    best = json.loads(path.read_text())
    for key in ("pruned", "parent"):
        if not best.get(key) or not Path(best[key]).is_file():
            raise InputError(
                f"{path}: {key}: model file {best.get(key)!r} not found; rerun evaluate"
            )
    return best


def pick_windows(
    test: np.ndarray, labels: np.ndarray, meta: pd.DataFrame, per_class: int, seed: int
) -> np.ndarray:
    """Up to `per_class` test windows of every fault class whose fault region is not empty,
    drawn at random (seeded), sorted by class then window."""
    rng = np.random.default_rng(seed)
    chosen = []
    for cls in range(1, len(CLASS_NAMES)):
        pool = test[(labels[test] == cls) & (meta.fault_col_start.to_numpy()[test] >= 0)]
        chosen.append(np.sort(rng.choice(pool, min(per_class, len(pool)), replace=False)))
    return np.concatenate(chosen).astype(np.int64)


def _example(chosen: np.ndarray, meta: pd.DataFrame) -> int:
    """Position in `chosen` of the window to draw: the most fault seconds, not fully covered
    (row normalisation flattens a fault that spans the whole window)."""
    sel = meta.iloc[chosen]
    visible = ~sel.fully_covered.to_numpy(dtype=bool)
    overlap = np.where(visible, sel.fault_overlap_s.to_numpy(), -1.0)
    return int(np.argmax(overlap))


def explain_net(
    net: nn.Module,
    model_meta: ModelMeta,
    sdi: np.ndarray,
    labels: np.ndarray,
    regions: np.ndarray,
    layers: list[int],
    method: str,
    target: str,
) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    """CAMs [L, B, S, S], back-projections [L, B, 15, 31] and one score row per layer x window."""
    index = index_map(model_meta.augment_method, model_meta.image_size)  # for the back-projection
    images = net_input(sdi, model_meta)
    with torch.inference_mode():
        logits = net.eval()(images)
    predicted = logits.argmax(1).numpy()
    # a net whose scores do not move with its input has zero gradients, hence empty maps
    spread = float(logits.std(0).max()) if len(logits) > 1 else float("nan")
    classes = labels if target == "label" else predicted
    cams = layer_cams(net, images, classes, layers, method)
    grids = np.zeros((*cams.shape[:2], *regions.shape[1:]))
    rows = []
    for i, region in enumerate(regions):
        region_img = region_image(region, index)
        sensor_rows = region.any(axis=1)
        sensor_uniform = float(
            region_image(np.repeat(sensor_rows[:, None], region.shape[1], 1), index).mean()
        )
        for li, layer in enumerate(layers):
            cam = cams[li, i]
            grids[li, i], _ = back_project(cam, index)
            total = cam.sum()
            rows.append(
                {
                    "layer": layer,
                    "window": i,
                    "class": CLASS_NAMES[labels[i]],
                    "predicted": CLASS_NAMES[predicted[i]],
                    "relevance_mass": relevance_mass(cam, region_img),
                    "pointing": pointing_hit(cam, region_img),
                    "uniform": float(region_img.mean()),
                    "sensor_mass": float(grids[li, i][sensor_rows].sum() / total)
                    if total > 0
                    else float("nan"),
                    "sensor_uniform": sensor_uniform,
                    "empty": not total > 0,
                    "output_spread": spread,
                }
            )
    return cams, grids, pd.DataFrame(rows)


def summarise(per_window: pd.DataFrame) -> pd.DataFrame:
    """Mean scores per net x layer x class and over all fault classes (empty maps left out)."""
    keys = ["net", "layer"]
    cols = ["relevance_mass", "pointing", "uniform", "sensor_mass", "sensor_uniform"]

    def agg(df: pd.DataFrame, by: list[str]) -> pd.DataFrame:
        out = df.groupby(by, sort=False)[cols].mean()
        out["windows"] = df.groupby(by, sort=False).size()
        out["empty_maps"] = df.groupby(by, sort=False).empty.sum()
        out["output_spread"] = df.groupby(by, sort=False).output_spread.first()
        return out.reset_index()

    by_class = agg(per_window, [*keys, "class"])
    overall = agg(per_window, keys).assign(**{"class": ALL})
    order = [*keys, "class", "windows", "empty_maps", *cols, "output_spread"]
    return pd.concat([overall, by_class], ignore_index=True)[order]


def sensor_shares(
    grids: dict[str, np.ndarray], labels: np.ndarray, layers: list[int]
) -> pd.DataFrame:
    """Mean share of each net's back-projected CAM on every SDI row (sensor), per layer and
    class."""
    rows = []
    for net, grid in grids.items():
        totals = grid.sum(axis=(2, 3), keepdims=True)
        shares = np.divide(grid, totals, out=np.zeros_like(grid), where=totals > 0).sum(
            axis=3
        )  # [L, B, 15]
        for li, layer in enumerate(layers):
            for cls in dict.fromkeys(labels):
                mean = shares[li, labels == cls].mean(axis=0)
                rows.append(
                    {
                        "net": net,
                        "layer": layer,
                        "class": CLASS_NAMES[cls],
                        **dict(zip(signals.NAMES, mean, strict=True)),
                    }
                )
    return pd.DataFrame(rows)


def markdown(summary: pd.DataFrame, header: str, last: int, resolving: int | None) -> str:
    overall = summary[summary["class"] == ALL]
    header += (
        " A sensor row is one pixel row of the inflated image; the deepest listed layer whose "
        "map resolves "
        f"it is layer {resolving} (deeper maps pool 2^b x 2^b pixels per cell)."
        if resolving
        else " No listed layer's map resolves one sensor row (only layers 1 and 2 keep full "
        "resolution)."
    )
    lines = [
        header,
        "",
        (
            "All fault classes, per layer (relevance mass = share of the CAM inside the fault "
            "region; pointing = share of maps whose maximum lies inside it; uniform = the "
            "region's area share):"
        ),
        "",
        (
            "| layer | net | windows | relevance mass | uniform | pointing | uniform | "
            "faulty-sensor rows | uniform |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in overall.sort_values(["layer", "net"]).itertuples():
        lines.append(
            f"| {r.layer} | {r.net} | {r.windows} | {r.relevance_mass:.3f} | {r.uniform:.3f} | "
            f"{r.pointing:.3f} | {r.uniform:.3f} | {r.sensor_mass:.3f} | {r.sensor_uniform:.3f} |"
        )
    for r in overall[overall.empty_maps == overall.windows].drop_duplicates("net").itertuples():
        lines += [
            "",
            (
                f"**{r.net}: every map is empty.** Its class scores do not vary over these windows "
                f"(largest standard deviation of a logit: {r.output_spread:.2g}), so every "
                "gradient is zero and "
                "there is nothing to explain; a net that has not learned the faults cannot look "
                "at them."
            ),
        ]
    lines += [
        "",
        f"Layer {last}, per class:",
        "",
        (
            "| class | net | windows | relevance mass | uniform | pointing | faulty-sensor rows | "
            "uniform |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    per_class = summary[(summary["class"] != ALL) & (summary.layer == last)]
    for r in per_class.to_dict("records"):  # by name: "class" is not a namedtuple field
        lines.append(
            f"| {r['class']} | {r['net']} | {r['windows']} | {r['relevance_mass']:.3f} | "
            f"{r['uniform']:.3f} | "
            f"{r['pointing']:.3f} | {r['sensor_mass']:.3f} | {r['sensor_uniform']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def _layer_metrics(summary: pd.DataFrame, layer: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for r in summary[(summary["class"] == ALL) & (summary.layer == layer)].itertuples():
        scores = {
            "relevance_mass": r.relevance_mass,
            "pointing": r.pointing,
            "uniform": r.uniform,
            "sensor_mass": r.sensor_mass,
            "output_spread": r.output_spread,
        }
        out[r.net] = {
            **{k: float(v) if np.isfinite(v) else None for k, v in scores.items()},
            "windows": int(r.windows),
            "empty_maps": int(r.empty_maps),
        }
    return out


def metrics(summary: pd.DataFrame, last: int, resolving: int | None) -> dict[str, Any]:
    """DVC metrics of the last layer and, under `resolving`, of the deepest layer that resolves
    a sensor row; a score with no map to average is null (JSON has no NaN)."""
    out: dict[str, Any] = {"layer": last, **_layer_metrics(summary, last)}
    out["resolving"] = {
        "layer": resolving,
        **(_layer_metrics(summary, resolving) if resolving else {}),
    }
    return out


def run(cfg: Config) -> None:
    gc = cfg.gradcam
    art = Artifacts.of(cfg)
    reports = art.reports
    best = read_best(art)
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
    out = reports / "gradcam"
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
            print(
                f"gradcam: {name}: {len(chosen)} windows x {len(layers)} layers ({gc.method}, "
                f"target {gc.target})"
            )
        per_window = pd.concat(scored, ignore_index=True)
        summary = summarise(per_window)
        index = index_map(model_meta.augment_method, model_meta.image_size)
        images = to_images(torch.from_numpy(x), torch.from_numpy(index), 0.0, 1.0)[:, 0].numpy()
        for cls in range(1, len(CLASS_NAMES)):
            members = np.flatnonzero(y == cls)
            if len(members) == 0:
                continue
            i = members[_example(chosen[members], meta)]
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
        summary.to_csv(reports / "gradcam_scores.csv", index=False, float_format="%.4f")
        write_text(reports / "gradcam_scores.md", markdown(summary, header, last, resolving))
        sensor_shares(grids, y, layers).to_csv(
            reports / "gradcam_sensors.csv", index=False, float_format="%.4f"
        )
        m = metrics(summary, last, resolving)
        write_text(
            reports / "gradcam_metrics.json", json.dumps(m, indent=2, allow_nan=False) + "\n"
        )
        mlflow.log_metrics(tracking.metric_values(m))
        for name in (
            "gradcam_scores.csv",
            "gradcam_scores.md",
            "gradcam_sensors.csv",
            "gradcam_metrics.json",
        ):
            mlflow.log_artifact(str(reports / name))
        mlflow.log_artifacts(str(out), "gradcam")
    for r in summary[(summary["class"] == ALL) & (summary.layer == last)].itertuples():
        print(
            f"gradcam: {r.net}, layer {last}: relevance mass {r.relevance_mass:.3f} (uniform "
            f"{r.uniform:.3f}), "
            f"pointing {r.pointing:.3f}, {r.empty_maps} empty maps of {r.windows}"
        )
