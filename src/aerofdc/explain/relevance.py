"""How much of each net's Grad-CAM falls on the injected fault, over many windows: test windows
picked per fault class, each net's maps of them scored (aerofdc.explain.gradcam), the scores
summarised per net x layer x class and over all fault classes (`ALL`), and the DVC metrics."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import nn

from aerofdc.data import signals
from aerofdc.data.augment import index_map
from aerofdc.data.faults import CLASS_NAMES
from aerofdc.explain.gradcam import (
    back_project,
    layer_cams,
    pointing_hit,
    region_image,
    relevance_mass,
)
from aerofdc.nets.modelfile import ModelMeta, net_input

ALL = "all faults"  # the `class` of a summary row over every fault class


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


def example_window(chosen: np.ndarray, meta: pd.DataFrame) -> int:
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
