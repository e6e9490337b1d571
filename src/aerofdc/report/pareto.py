"""reports/prune/pareto.csv and pareto.png: each criterion's Pareto front of its Optuna trials
(validation accuracy of the trial recipe against parameters), with the net the prune stage took
inside the budget and what that net reached once fully re-trained, and the nets its search for
the near net re-trained (crosses; the near net ringed, the accuracy it had to reach dotted)."""

from __future__ import annotations

from typing import Any

import pandas as pd
from matplotlib.figure import Figure

FRONT_COLUMNS = ("criterion", "trial", "ratio", "parameters", "macs", "val_acc", "chosen")


def pareto_table(summaries: dict[str, dict[str, Any]]) -> pd.DataFrame:
    """The front of every criterion from prune's summary.json files, in their order, by size."""
    rows = [
        {"criterion": criterion, **{k: t[k] for k in FRONT_COLUMNS[1:]}}
        for criterion, summary in summaries.items()
        for t in sorted(summary.get("front", []), key=lambda t: t["parameters"])
    ]
    return pd.DataFrame(rows, columns=list(FRONT_COLUMNS))


def pareto_figure(front: pd.DataFrame, summaries: dict[str, dict[str, Any]]) -> Figure:
    """Accuracy against parameters (log), a step line per criterion's front, the budget, and each
    chosen net's trial score joined to its fully re-trained fold-0 validation accuracy."""
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots()
    for i, (criterion, part) in enumerate(front.groupby("criterion", sort=False)):
        colour = f"C{i}"
        ax.step(part.parameters, part.val_acc, where="post", color=colour, marker="o", ms=4)
        chosen = part[part.chosen.astype(bool)]
        fold0 = summaries[criterion]["folds"][0]
        for c in chosen.itertuples():
            ax.annotate(
                "",
                (fold0["parameters"], fold0["val_acc"]),
                (c.parameters, c.val_acc),
                arrowprops={"arrowstyle": "->", "color": colour, "alpha": 0.6},
            )
        ax.scatter(
            [fold0["parameters"]],
            [fold0["val_acc"]],
            marker="*",
            s=160,
            color=colour,
            label=f"{criterion}: front, and its budget net re-trained (star)",
        )
        near = summaries[criterion].get("near") or {}
        tried = near.get("tried", [])
        if tried:  # the near net's search: front nets re-trained on fold 0; the near net ringed
            ax.plot(
                [t["parameters"] for t in tried],
                [t["val_acc"] for t in tried],
                "x",
                color=colour,
                ms=7,
            )
        for t in tried:
            if t["ratio"] == near.get("ratio"):
                ax.scatter(
                    [t["parameters"]],
                    [t["val_acc"]],
                    s=160,
                    facecolors="none",
                    edgecolors=colour,
                    lw=1.5,
                )
        if "val_acc_floor" in near:
            ax.axhline(near["val_acc_floor"], color=colour, ls=":", lw=1)
    budgets = {s["param_budget"] for s in summaries.values()}
    for budget in budgets:
        ax.axvline(budget, color="red", ls="--", lw=1, label=f"budget {budget:,} parameters")
    ax.set(
        xscale="log",
        xlabel="parameters",
        ylabel="fold-0 validation accuracy",
        title="Optuna's Pareto front per criterion (trial recipe), its nets re-trained in full",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    return fig
