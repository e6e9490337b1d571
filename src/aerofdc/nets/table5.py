"""The paper's Table 5 from evaluate's per-fold rows (one per net and fold: criterion, fold, stage
before|after, accuracy, footprint, latency), the pick of the net that gets registered, and the
DVC metrics."""

from __future__ import annotations

from typing import Any

import pandas as pd


def table5(rows: pd.DataFrame) -> pd.DataFrame:
    """The paper's Table 5 per criterion from per-fold rows (columns criterion, fold, stage
    before|after, parameters, size_mib, size_mb, latency_ms, accuracy): mean over folds, the
    relative change (after - before) / before of the first four, and accuracy as a difference
    in points."""
    out = []
    for criterion, part in rows.groupby("criterion", sort=False):
        mean = part.groupby("stage")[
            ["parameters", "size_mib", "size_mb", "latency_ms", "accuracy"]
        ].mean()
        before, after = mean.loc["before"], mean.loc["after"]
        for quantity in ("parameters", "size_mib", "size_mb", "latency_ms"):
            out.append(
                {
                    "criterion": criterion,
                    "quantity": quantity,
                    "before": before[quantity],
                    "after": after[quantity],
                    "change": (after[quantity] - before[quantity]) / before[quantity],
                }
            )
        out.append(
            {
                "criterion": criterion,
                "quantity": "accuracy_pct",
                "before": 100 * before.accuracy,
                "after": 100 * after.accuracy,
                "change": 100 * (after.accuracy - before.accuracy),
            }
        )
    return pd.DataFrame(out)


def best_criterion(folds: pd.DataFrame) -> str:
    """Highest mean validation accuracy over folds, then lowest latency (never test accuracy)."""
    after = (
        folds[folds.stage == "after"]
        .groupby("criterion", sort=False)[["val_acc", "latency_ms"]]
        .mean()
    )
    return str(after.assign(neg=-after.val_acc).sort_values(["neg", "latency_ms"]).index[0])


def table5_metrics(folds: pd.DataFrame, best: str) -> dict[str, Any]:
    """Per net (unpruned, each criterion): accuracy, macro-F1, parameters, latency, size (and
    ratio) as means over folds, beside the picked criterion."""
    out: dict[str, Any] = {"best_criterion": best}
    unpruned = folds[folds.stage == "before"].drop_duplicates("fold")
    before = folds[folds.stage == "before"]  # latency measured beside each pruned net
    out["unpruned"] = {
        "accuracy": unpruned.accuracy.mean(),
        "macro_f1": unpruned.macro_f1.mean(),
        "parameters": int(unpruned.parameters.iloc[0]),
        "latency_ms": before.latency_ms.mean(),
        "size_mb": before.size_mb.mean(),
    }
    for criterion, part in folds[folds.stage == "after"].groupby("criterion", sort=False):
        out[criterion] = {
            "accuracy": part.accuracy.mean(),
            "macro_f1": part.macro_f1.mean(),
            "parameters": int(part.parameters.mean()),
            "latency_ms": part.latency_ms.mean(),
            "size_mb": part.size_mb.mean(),
            "ratio": part.ratio.iloc[0],
        }
    return out
