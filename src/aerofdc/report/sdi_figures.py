"""Figures of the SDIs: one example per class (stack, cf. paper Fig. 4) and an inflated image
(augment, cf. paper Fig. 7)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from aerofdc.data import signals
from aerofdc.data.faults import CLASS_NAMES, N_CLASSES
from aerofdc.report.figure import Figure, outline, save_figure


def _example_index(labels: np.ndarray, cls: int, meta: pd.DataFrame | None) -> int | None:
    """Deterministic example window of class `cls`, or None if the class is absent.

    Without meta: the first window of the class. With meta: among windows not fully covered
    by a drift/loss (those look clean after row normalisation), the first with the largest
    fault overlap, so the fault is as visible as it gets.
    """
    idx = np.flatnonzero(labels == cls)
    if idx.size == 0:
        return None
    if meta is None:
        return int(idx[0])
    sel = meta.iloc[idx]
    if "fully_covered" in sel and not sel["fully_covered"].all():
        idx = idx[~sel["fully_covered"].to_numpy(dtype=bool)]
        sel = meta.iloc[idx]
    if "fault_overlap_s" in sel:
        return int(idx[np.argmax(sel["fault_overlap_s"].to_numpy())])  # argmax: first of ties
    return int(idx[0])


def plot_sdi_examples(
    sdi: np.ndarray,
    labels: np.ndarray,
    path: str | os.PathLike,
    meta: pd.DataFrame | None = None,
) -> Path:
    """One example SDI per class 0..9 in a 2 x 5 grayscale grid (cf. paper Fig. 4), as PNG.

    `sdi` is [N, 15, 31] in [0, 1], `labels` [N] class indices; `meta` (optional, the
    `sdi.stack_flight` meta aligned with `sdi`) lets the example be the most visible fault.
    A class without windows gets an empty panel saying so. Returns the written path.
    """
    sdi = np.asarray(sdi)
    labels = np.asarray(labels)
    if sdi.ndim != 3 or len(sdi) != len(labels):
        raise ValueError(
            f"sdi must be [N, 15, C] aligned with labels, got {sdi.shape}, {labels.shape}"
        )
    if meta is not None and len(meta) != len(labels):
        raise ValueError("meta must have one row per SDI")

    fig = Figure(figsize=(15, 7), layout="constrained")
    axes = fig.subplots(2, 5, squeeze=False)
    for cls in range(N_CLASSES):
        ax = axes.flat[cls]
        ax.set_title(f"{cls}: {CLASS_NAMES[cls]}", fontsize=10)
        i = _example_index(labels, cls, meta)
        if i is None:
            ax.text(
                0.5,
                0.5,
                "no window\nof this class",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        ax.imshow(sdi[i], cmap="gray", vmin=0.0, vmax=1.0, aspect="auto", interpolation="nearest")
        ax.set_xticks([0, sdi.shape[2] - 1])
        ax.set_xticklabels(["t-30 s", "t"], fontsize=7)
        if cls % 5 == 0:  # row names only on the grid's left column
            ax.set_yticks(range(signals.N_SIGNALS))
            ax.set_yticklabels(signals.NAMES, fontsize=7)
        else:
            ax.set_yticks([])
    fig.suptitle("One sensor data image per fault class (cf. paper Fig. 4)")
    out = Path(path)
    save_figure(fig, out)
    return out


def plot_inflation(
    sdi: np.ndarray,
    image: np.ndarray,
    fault: np.ndarray,
    inflated_fault: np.ndarray,
    title: str,
    path: str | os.PathLike,
) -> Path:
    """An SDI [15, 31] and its inflated image [S, S], the fault region outlined in red on both
    (`fault` [15, 31] and `inflated_fault` [S, S] boolean masks); cf. paper Fig. 7."""
    fig = Figure(figsize=(11, 4.6), layout="constrained")
    left, right = fig.subplots(1, 2, width_ratios=[1.4, 1])
    left.imshow(sdi, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    left.set_yticks(range(signals.N_SIGNALS), signals.NAMES, fontsize=7)
    left.set_xlabel("column (t_end - 30 s ... t_end)")
    left.set_title("SDI 15x31")
    right.imshow(image, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    right.set_title(f"inflated {image.shape[0]}x{image.shape[1]}")
    outline(left, fault, 1.0)
    outline(right, inflated_fault, 1.0)
    fig.suptitle(title)
    path = Path(path)
    save_figure(fig, path)
    return path
