"""What every figure shares: matplotlib's Agg canvas (no display needed), an atomic PNG write
and the red outline of a fault region. One module per concept draws on it (so restyling a
Grad-CAM figure reruns the gradcam stage only): flight_figures, sdi_figures, training_figures,
evaluation_figures, gradcam_figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from aerofdc.io import atomic_file

__all__ = ["Figure", "outline", "save_figure"]


def save_figure(fig: Figure, path: Path) -> None:
    """`fig` as a 150 dpi PNG at `path`, written beside it and renamed: a crash never leaves a
    half-written file."""
    with atomic_file(path) as tmp:
        fig.savefig(tmp, format="png", dpi=150)


def outline(ax: Axes, mask: np.ndarray, width: float = 0.8) -> None:
    """Outline a boolean mask (a fault region) in red."""
    if mask.any():
        ax.contour(mask.astype(float), levels=[0.5], colors="red", linewidths=width)
