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


def summary(points: pd.DataFrame, recipe: str, full_recipe: str = "") -> pd.DataFrame:
    """One row per criterion: its Spearman rho over the ratios, how many, the trial and the full
    re-training's recipes, and what each costs (median seconds)."""
    rows = []
    for criterion, part in points.groupby("criterion", sort=False):
        rho = spearmanr(part.trial_val_acc, part.full_val_acc).statistic
        rows.append(
            {
                "criterion": criterion,
                "spearman_rho": float(rho),
                "ratios": len(part),
                "trial_recipe": recipe,
                "full_recipe": full_recipe,
                "trial_seconds": float(part.trial_seconds.median()),
                "full_seconds": float(part.full_seconds.median()),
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
