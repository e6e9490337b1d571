"""Figures of the reproduction. Drawn with matplotlib's Agg canvas (no display needed)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from aerofdc.data import signals
from aerofdc.data.faults import CLASS_NAMES, N_CLASSES
from aerofdc.io import atomic_file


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


def _save_atomic(fig: Figure, path: Path) -> None:
    # write beside the target and rename, so a crash never leaves a half-written PNG
    with atomic_file(path) as tmp:
        fig.savefig(tmp, format="png", dpi=150)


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
        raise ValueError(f"sdi must be [N, 15, C] aligned with labels, got {sdi.shape}, "
                         f"{labels.shape}")
    if meta is not None and len(meta) != len(labels):
        raise ValueError("meta must have one row per SDI")

    fig = Figure(figsize=(15, 7), layout="constrained")
    axes = fig.subplots(2, 5, squeeze=False)
    for cls in range(N_CLASSES):
        ax = axes.flat[cls]
        ax.set_title(f"{cls}: {CLASS_NAMES[cls]}", fontsize=10)
        i = _example_index(labels, cls, meta)
        if i is None:
            ax.text(0.5, 0.5, "no window\nof this class", ha="center", va="center",
                    transform=ax.transAxes)
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        ax.imshow(sdi[i], cmap="gray", vmin=0.0, vmax=1.0, aspect="auto",
                  interpolation="nearest")
        ax.set_xticks([0, sdi.shape[2] - 1])
        ax.set_xticklabels(["t-30 s", "t"], fontsize=7)
        if cls % 5 == 0:  # row names only on the grid's left column
            ax.set_yticks(range(signals.N_SIGNALS))
            ax.set_yticklabels(signals.NAMES, fontsize=7)
        else:
            ax.set_yticks([])
    fig.suptitle("One sensor data image per fault class (cf. paper Fig. 4)")
    out = Path(path)
    _save_atomic(fig, out)
    return out


def plot_flight_trace(table: pd.DataFrame, title: str, path: str | os.PathLike) -> Path:
    """Altitude, airspeed, attitude and alpha/beta over time, so a reader sees how a flight
    flew. `table` is a simulate-stage flight table (true_ columns, h_agl_m)."""
    t = table[signals.TIME_COLUMN].to_numpy() / 60.0
    true = {s.name: table[signals.true_column(s.column)].to_numpy() for s in signals.SIGNALS}
    fig = Figure(figsize=(9, 8), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(t, table["h_agl_m"].to_numpy(), color="k")
    axes[0].set_ylabel("height above\nground [m]")
    axes[1].plot(t, true["V"], color="k")
    axes[1].set_ylabel("V [m/s]")
    for name, colour in (("theta", "C0"), ("phi", "C1")):
        axes[2].plot(t, true[name], color=colour, label=name)
    heading = axes[2].twinx()
    heading.plot(t, true["psi"], ".", color="C2", ms=1, label="psi")  # dots: no line at 360->0
    heading.set_ylabel("psi [deg]", color="C2")
    axes[2].set_ylabel("attitude [deg]")
    axes[2].legend(loc="upper left", fontsize=8)
    for name, colour in (("alpha", "C3"), ("beta", "C4")):
        axes[3].plot(t, true[name], color=colour, lw=0.8, label=name)
    axes[3].set_ylabel("[deg]")
    axes[3].legend(loc="upper left", fontsize=8)
    axes[3].set_xlabel("time [min]")
    fig.suptitle(title)
    path = Path(path)
    _save_atomic(fig, path)
    return path


def plot_injection(clean: pd.DataFrame, faulty: pd.DataFrame, faults: pd.DataFrame, path: str | os.PathLike,
                   minutes: float = 10.0) -> Path:
    """Clean (black) and fault-injected (red) V, alpha, beta, q and Gz over the first minutes of
    a flight, with the fault cases shaded (cf. paper Fig. 2)."""
    t = clean[signals.TIME_COLUMN].to_numpy()
    keep = t <= t[0] + minutes * 60
    names = ("V", "alpha", "beta", "q", "Gz")
    fig = Figure(figsize=(10, 9), layout="constrained")
    axes = fig.subplots(len(names), 1, sharex=True)
    for ax, name in zip(axes, names):
        s = signals.SIGNALS[signals.row(name)]
        ax.plot(t[keep], faulty[s.column].to_numpy()[keep], color="red", lw=0.7)
        ax.plot(t[keep], clean[s.column].to_numpy()[keep], color="black", lw=0.7)
        ax.set_ylabel(f"{name} [{s.unit}]")
        for f in faults.itertuples():
            if f.start_s <= t[keep][-1]:
                ax.axvspan(f.start_s, f.end_s, color="C0", alpha=0.12)
    for f in faults.itertuples():
        if f.start_s <= t[keep][-1]:
            axes[0].text(f.start_s, 1.02, f"case {f.case}", transform=axes[0].get_xaxis_transform(), fontsize=7)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Fault injection: clean (black) and measured with faults (red); cf. paper Fig. 2")
    path = Path(path)
    _save_atomic(fig, path)
    return path


def _outline(ax, mask: np.ndarray, width: float = 0.8) -> None:
    """Outline a boolean mask (a fault region) in red."""
    if mask.any():
        ax.contour(mask.astype(float), levels=[0.5], colors="red", linewidths=width)


def plot_inflation(sdi: np.ndarray, image: np.ndarray, fault: np.ndarray, inflated_fault: np.ndarray,
                   title: str, path: str | os.PathLike) -> Path:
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
    _outline(left, fault, 1.0)
    _outline(right, inflated_fault, 1.0)
    fig.suptitle(title)
    path = Path(path)
    _save_atomic(fig, path)
    return path


def plot_training_curves(history: pd.DataFrame, title: str, path: str | os.PathLike) -> Path:
    """Loss and accuracy per epoch for train, val and test (one fold's history.csv)."""
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    loss_ax, acc_ax = fig.subplots(1, 2)
    for split, style in (("train", "-"), ("val", "--"), ("test", ":")):
        loss_ax.plot(history.epoch, history[f"{split}_loss"], style, label=split)
        acc_ax.plot(history.epoch, history[f"{split}_acc"], style, label=f"{split} accuracy")
    acc_ax.plot(history.epoch, history.test_f1, "-.", label="test macro-F1")
    loss_ax.set(xlabel="epoch", ylabel="cross-entropy", title="loss")
    acc_ax.set(xlabel="epoch", ylim=(0, 1), title="accuracy")
    for ax in (loss_ax, acc_ax):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    path = Path(path)
    _save_atomic(fig, path)
    return path


def plot_method_curves(histories: dict[tuple[str, int], pd.DataFrame], path: str | os.PathLike) -> Path:
    """Validation and test accuracy per epoch, one line per method (mean over its folds)."""
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    val_ax, test_ax = fig.subplots(1, 2, sharey=True)
    for method in dict.fromkeys(m for m, _ in histories):
        runs = [h.set_index("epoch") for (m, _), h in histories.items() if m == method]
        mean = pd.concat(runs).groupby(level=0).mean()
        val_ax.plot(mean.index, mean.val_acc, label=method)
        test_ax.plot(mean.index, mean.test_acc, label=method)
    val_ax.set(xlabel="epoch", ylabel="accuracy (mean over folds)", title="validation", ylim=(0, 1))
    test_ax.set(xlabel="epoch", title="test")
    for ax in (val_ax, test_ax):
        ax.grid(alpha=0.3)
    test_ax.legend(fontsize=8)
    path = Path(path)
    _save_atomic(fig, path)
    return path


def plot_tuning(trials: pd.DataFrame, budget: int, title: str, path: str | os.PathLike) -> Path:
    """Optuna trials: validation accuracy against the pruning ratio and the parameter count,
    the budget as a line, the chosen trial marked (and latency, for a Pareto study)."""
    pareto = "latency_ms" in trials
    fig = Figure(figsize=(12 if pareto else 9, 3.8), layout="constrained")
    if trials.empty:
        fig.text(0.5, 0.5, title, ha="center", va="center")
        _save_atomic(fig, Path(path))
        return Path(path)
    axes = fig.subplots(1, 3 if pareto else 2)
    chosen = trials[trials.chosen]
    axes[0].scatter(trials.ratio, trials.val_acc, c=np.where(trials.within_budget, "tab:blue", "tab:gray"))
    axes[0].scatter(chosen.ratio, chosen.val_acc, s=120, facecolors="none", edgecolors="red", label="chosen")
    axes[0].set(xlabel="pruning ratio", ylabel="validation accuracy")
    axes[1].scatter(trials.parameters, trials.val_acc, c=np.where(trials.within_budget, "tab:blue", "tab:gray"))
    axes[1].axvline(budget, color="red", ls="--", label=f"budget {budget:,}")
    axes[1].set(xlabel="parameters", xscale="log")
    if pareto:
        axes[2].scatter(trials.latency_ms, trials.val_acc)
        axes[2].scatter(chosen.latency_ms, chosen.val_acc, s=120, facecolors="none", edgecolors="red")
        axes[2].set(xlabel="latency [ms], batch 1", title="accuracy vs latency")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle(title)
    path = Path(path)
    _save_atomic(fig, path)
    return path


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
            ax.text(j, i, str(count), ha="center", va="center", fontsize=7,
                    color="white" if count > matrix.max() / 2 else "black")
    fig.colorbar(image, ax=ax, shrink=0.8)
    path = Path(path)
    _save_atomic(fig, path)
    return path


def plot_feature_maps(image: np.ndarray, before: np.ndarray, after: np.ndarray, title: str,
                      path: str | os.PathLike) -> Path:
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
    _save_atomic(fig, path)
    return path


def plot_gradcam(sdi: np.ndarray, image: np.ndarray, fault: np.ndarray, inflated_fault: np.ndarray,
                 nets: dict[str, tuple[np.ndarray, np.ndarray]], layers: list[int], title: str,
                 path: str | os.PathLike) -> Path:
    """The paper's Figs. 7-8 for one window, one row per net: the SDI [15, 31] and its inflated
    image [S, S] with the fault outlined in red, each layer's CAM [S, S] over the image, and
    the last layer's CAM folded back onto the SDI grid [15, 31] (`nets`: name -> (cams, grid))."""
    cols = 3 + len(layers)
    fig = Figure(figsize=(2.3 * cols, 2.6 * len(nets)), layout="constrained")
    axes = fig.subplots(len(nets), cols, squeeze=False, width_ratios=[1.6, 1, *[1] * len(layers), 1.6])
    for row, (name, (cams, grid)) in zip(axes, nets.items()):
        row[0].imshow(sdi, cmap="gray", vmin=0, vmax=1, interpolation="nearest", aspect="auto")
        row[0].set_yticks(range(signals.N_SIGNALS), signals.NAMES, fontsize=5)
        row[0].set_xticks([])
        row[0].set_title(f"{name}: SDI", fontsize=8)
        row[1].imshow(image, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        row[1].set_title("inflated", fontsize=8)
        for ax, layer, cam in zip(row[2:-1], layers, cams):
            ax.imshow(image, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
            ax.imshow(cam, cmap="jet", alpha=0.5, vmin=0, vmax=1, interpolation="bilinear")
            ax.set_title(f"conv {layer}", fontsize=8)
        row[-1].imshow(grid, cmap="magma", interpolation="nearest", aspect="auto")
        row[-1].set_yticks(range(signals.N_SIGNALS), signals.NAMES, fontsize=5)
        row[-1].set_xticks([])
        row[-1].set_title(f"conv {layers[-1]} CAM on the SDI", fontsize=8)
        for ax in (row[0], row[-1]):
            _outline(ax, fault)
        for ax in row[1:-1]:
            _outline(ax, inflated_fault)
            ax.axis("off")
    fig.suptitle(title, fontsize=9)
    path = Path(path)
    _save_atomic(fig, path)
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
    _save_atomic(fig, path)
    return path
