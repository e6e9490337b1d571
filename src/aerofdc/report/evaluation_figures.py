"""Figures of evaluate: confusion matrices and feature maps before and after pruning."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from aerofdc.data.faults import CLASS_NAMES, N_CLASSES
from aerofdc.report.figure import Figure, save_figure


def plot_confusion(matrix: np.ndarray, title: str, path: str | os.PathLike) -> Path:
    """A confusion matrix (rows: true class, columns: predicted), counts in the cells."""
    fig = Figure(figsize=(7.5, 6.5), layout="constrained")
    ax = fig.subplots()
    image = ax.imshow(matrix, cmap="Blues")
    names = [f"{i}: {n}" for i, n in enumerate(CLASS_NAMES)]
    ax.set_xticks(range(N_CLASSES), names, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(N_CLASSES), names, fontsize=7)
    ax.set(xlabel="predicted", ylabel="true", title=title)
    for (i, j), count in np.ndenumerate(matrix):
        if count:
            ax.text(
                j,
                i,
                str(count),
                ha="center",
                va="center",
                fontsize=7,
                color="white" if count > matrix.max() / 2 else "black",
            )
    fig.colorbar(image, ax=ax, shrink=0.8)
    path = Path(path)
    save_figure(fig, path)
    return path


def plot_feature_maps(
    image: np.ndarray, before: np.ndarray, after: np.ndarray, title: str, path: str | os.PathLike
) -> Path:
    """The input image and the first conv layer's feature maps (after ReLU) before and after
    pruning, one small panel per channel (cf. the paper's first-layer figure: many stay dark)."""
    cols = 16
    rows_b, rows_a = -(-len(before) // cols), -(-len(after) // cols)
    fig = Figure(figsize=(14, 1.0 * (rows_b + rows_a) + 2.5), layout="constrained")
    grid = fig.add_gridspec(rows_b + rows_a + 2, cols)
    ax = fig.add_subplot(grid[0:2, 0:2])
    ax.imshow(image, cmap="gray", interpolation="nearest")
    ax.set_title("input", fontsize=8)
    ax.axis("off")
    vmax = max(float(before.max()), float(after.max()), 1e-9)
    for offset, maps, label in ((2, before, "before"), (2 + rows_b, after, "after")):
        for k, fmap in enumerate(maps):
            a = fig.add_subplot(grid[offset + k // cols, k % cols])
            a.imshow(fmap, cmap="magma", vmin=0, vmax=vmax, interpolation="nearest")
            a.axis("off")
            if k == 0:
                a.set_title(f"{label} pruning: {len(maps)} maps", fontsize=8, loc="left")
    fig.suptitle(title)
    path = Path(path)
    save_figure(fig, path)
    return path
