"""Figures of Grad-CAM: the maps per class (cf. paper Figs. 7-8) and relevance by layer."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from aerofdc.data import signals
from aerofdc.report.figure import Figure, outline, save_figure


def plot_gradcam(
    sdi: np.ndarray,
    image: np.ndarray,
    fault: np.ndarray,
    inflated_fault: np.ndarray,
    nets: dict[str, tuple[np.ndarray, np.ndarray]],
    layers: list[int],
    title: str,
    path: str | os.PathLike,
) -> Path:
    """The paper's Figs. 7-8 for one window, one row per net: the SDI [15, 31] and its inflated
    image [S, S] with the fault outlined in red, each layer's CAM [S, S] over the image, and
    the last layer's CAM folded back onto the SDI grid [15, 31] (`nets`: name -> (cams, grid))."""
    cols = 3 + len(layers)
    fig = Figure(figsize=(2.3 * cols, 2.6 * len(nets)), layout="constrained")
    axes = fig.subplots(
        len(nets), cols, squeeze=False, width_ratios=[1.6, 1, *[1] * len(layers), 1.6]
    )
    for row, (name, (cams, grid)) in zip(axes, nets.items(), strict=False):
        row[0].imshow(sdi, cmap="gray", vmin=0, vmax=1, interpolation="nearest", aspect="auto")
        row[0].set_yticks(range(signals.N_SIGNALS), signals.NAMES, fontsize=5)
        row[0].set_xticks([])
        row[0].set_title(f"{name}: SDI", fontsize=8)
        row[1].imshow(image, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        row[1].set_title("inflated", fontsize=8)
        for ax, layer, cam in zip(row[2:-1], layers, cams, strict=False):
            ax.imshow(image, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
            ax.imshow(cam, cmap="jet", alpha=0.5, vmin=0, vmax=1, interpolation="bilinear")
            ax.set_title(f"conv {layer}", fontsize=8)
        row[-1].imshow(grid, cmap="magma", interpolation="nearest", aspect="auto")
        row[-1].set_yticks(range(signals.N_SIGNALS), signals.NAMES, fontsize=5)
        row[-1].set_xticks([])
        row[-1].set_title(f"conv {layers[-1]} CAM on the SDI", fontsize=8)
        for ax in (row[0], row[-1]):
            outline(ax, fault)
        for ax in row[1:-1]:
            outline(ax, inflated_fault)
            ax.axis("off")
    fig.suptitle(title, fontsize=9)
    path = Path(path)
    save_figure(fig, path)
    return path


def plot_relevance(overall: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Relevance mass and pointing game per layer, one line per net, beside a uniform map's
    score (columns net, layer, relevance_mass, pointing, uniform)."""
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    mass_ax, point_ax = fig.subplots(1, 2, sharey=True)
    for net, part in overall.groupby("net", sort=False):
        part = part.sort_values("layer")
        mass_ax.plot(part.layer, part.relevance_mass, "o-", label=net)
        point_ax.plot(part.layer, part.pointing, "o-", label=net)
    uniform = overall.groupby("layer").uniform.mean()
    for ax in (mass_ax, point_ax):
        ax.plot(uniform.index, uniform.values, "k--", label="uniform map")
        ax.set_xticks(uniform.index)
        ax.set(xlabel="conv layer", ylim=(0, 1))
        ax.grid(alpha=0.3)
    mass_ax.set(ylabel="share", title="relevance mass: CAM share inside the fault region")
    point_ax.set(title="pointing game: CAM maximum inside the region")
    point_ax.legend(fontsize=8)
    path = Path(path)
    save_figure(fig, path)
    return path
