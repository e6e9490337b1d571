"""What `make fidelity` found (aerofdc.studies.fidelity): per criterion, the Spearman rank
correlation between a tuning trial's score and the validation accuracy of the same ratio fully
re-trained, and the figure of both against the ratio's parameters."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

from aerofdc.report.figure import Figure

# one row per criterion x ratio (aerofdc.studies.fidelity.measure)
POINT_COLUMNS = (
    "criterion",
    "ratio",
    "parameters",
    "trial_val_acc",
    "trial_seconds",
    "full_val_acc",
    "full_seconds",
)


RHO_TARGET = 0.8  # the rank correlation a trial recipe is to reach
PATIENCE = (1, 2, 3, 4, 5)  # early stopping's patience, tried on the full re-trainings' curves
# reports/prune/patience.csv: a row per patience
PATIENCE_COLUMNS = ("patience", "retrainings", "stopped_early", "epochs_saved", "most_lost")


def early_stopping(curves: list[list[float]], patience: int) -> tuple[int, int, float]:
    """What Lightning's EarlyStopping on validation accuracy (mode max, no min_delta) with
    `patience` would have done to these re-trainings, each one validation accuracy per epoch:
    how many it ends before their last epoch, the epochs it saves in all, and the most
    accuracy one loses against running to its end (the weights are the stopping epoch's)."""
    stopped, saved, lost = 0, 0, 0.0
    for curve in curves:
        best, waited, stop = -np.inf, 0, len(curve)
        for epoch, acc in enumerate(curve, 1):
            best, waited = (acc, 0) if acc > best else (best, waited + 1)
            if waited >= patience:
                stop = epoch
                break
        stopped += stop < len(curve)
        saved += len(curve) - stop
        lost = max(lost, curve[-1] - curve[stop - 1])
    return stopped, saved, lost


def patience_table(curves: dict[str, list[list[float]]]) -> pd.DataFrame:
    """early_stopping over every criterion's full re-trainings, a row per PATIENCE."""
    every = [c for per_criterion in curves.values() for c in per_criterion]
    return pd.DataFrame(
        [(p, len(every), *early_stopping(every, p)) for p in PATIENCE],
        columns=list(PATIENCE_COLUMNS),
    )


def early_ranking(curves: list[list[float]]) -> tuple[float, float]:
    """Of full re-trainings' validation accuracy epoch by epoch (one curve per ratio): the first
    epoch from which the ranking after it, and after every later epoch, has a Spearman rho of
    at least RHO_TARGET with the last epoch's; and that rho (what a trial that is the start of
    the full re-training would reach). NaN, NaN without curves."""
    epochs = min((len(c) for c in curves), default=0)
    if len(curves) < 2 or epochs == 0:
        return float("nan"), float("nan")
    final = [c[epochs - 1] for c in curves]
    rhos = [float(spearmanr([c[e] for c in curves], final).statistic) for e in range(epochs)]
    first = next(e for e in range(epochs) if all(r >= RHO_TARGET for r in rhos[e:]))
    return float(first + 1), rhos[first]


def summary(
    points: pd.DataFrame,
    recipe: str,
    full_recipe: str = "",
    curves: dict[str, list[list[float]]] | None = None,
) -> pd.DataFrame:
    """One row per criterion: its Spearman rho over the ratios, how many, the trial and the full
    re-training's recipes, what each costs (median seconds), and from which epoch the full
    re-training's own `curves` (per criterion, one per ratio) rank the ratios (early_ranking)."""
    rows = []
    for criterion, part in points.groupby("criterion", sort=False):
        rho = spearmanr(part.trial_val_acc, part.full_val_acc).statistic
        epoch, early_rho = early_ranking((curves or {}).get(str(criterion), []))
        rows.append(
            {
                "criterion": criterion,
                "spearman_rho": float(rho),
                "ratios": len(part),
                "trial_recipe": recipe,
                "full_recipe": full_recipe,
                "trial_seconds": float(part.trial_seconds.median()),
                "full_seconds": float(part.full_seconds.median()),
                "full_ranks_from_epoch": epoch,
                "full_rho_from_then": early_rho,
            }
        )
    return pd.DataFrame(rows)


def figure(points: pd.DataFrame, rho: pd.DataFrame, recipe: str) -> Figure:
    """Per criterion, both scores against the parameters the ratio keeps (log scale)."""
    criteria = list(rho.criterion)
    fig = Figure(figsize=(3.2 * len(criteria), 3.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(criteria), sharey=True))
    for ax, (_, row) in zip(axes, rho.iterrows(), strict=True):
        part = points[points.criterion == row.criterion].sort_values("parameters")
        ax.plot(part.parameters, 100 * part.full_val_acc, "o-", label="fully re-trained")
        ax.plot(part.parameters, 100 * part.trial_val_acc, "s--", label="tuning trial")
        ax.set_xscale("log")
        ax.set_title(f"{row.criterion}: rho = {row.spearman_rho:.2f}")
        ax.set_xlabel("parameters")
    axes[0].set_ylabel("validation accuracy [%]")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Does a trial rank the ratios? trial: {recipe}", fontsize=9)
    return fig
