"""Figures of training: a fold's curves (finetune), the methods side by side (compare) and the
tuning trials (prune)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from aerofdc.report.figure import Figure, save_figure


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
    save_figure(fig, path)
    return path


def plot_method_curves(
    histories: dict[tuple[str, int], pd.DataFrame], path: str | os.PathLike
) -> Path:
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
    save_figure(fig, path)
    return path


def plot_tuning(trials: pd.DataFrame, budget: int, title: str, path: str | os.PathLike) -> Path:
    """Optuna trials: validation accuracy against the pruning ratio and the parameter count, the
    Pareto front as a line, the budget as a line, the chosen trial marked."""
    fig = Figure(figsize=(9, 3.8), layout="constrained")
    if trials.empty:
        fig.text(0.5, 0.5, title, ha="center", va="center")
        save_figure(fig, Path(path))
        return Path(path)
    axes = fig.subplots(1, 2)
    chosen = trials[trials.chosen]
    colours = np.where(trials.within_budget, "tab:blue", "tab:gray")
    for ax, x in zip(axes, ("ratio", "parameters"), strict=True):
        ax.scatter(trials[x], trials.val_acc, c=colours)
        ax.scatter(
            chosen[x], chosen.val_acc, s=120, facecolors="none", edgecolors="red", label="chosen"
        )
    front = trials[trials.on_front.astype(bool)].sort_values("parameters")
    axes[1].step(front.parameters, front.val_acc, where="post", color="tab:blue", alpha=0.5)
    axes[1].axvline(budget, color="red", ls="--", label=f"budget {budget:,}")
    axes[0].set(xlabel="pruning ratio", ylabel="validation accuracy (trial recipe)")
    axes[1].set(xlabel="parameters", xscale="log", title="Pareto front (line)")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle(title)
    path = Path(path)
    save_figure(fig, path)
    return path
