"""The paper's Table 5 from evaluate's per-fold rows (one per net and fold: criterion, pruned net
budget|near, fold, stage before|after, accuracy, footprint, latency), the pick of the net that
gets registered, and the DVC metrics."""

from __future__ import annotations

from typing import Any

import pandas as pd


def table5(rows: pd.DataFrame) -> pd.DataFrame:
    """The paper's Table 5 per criterion and pruned net from per-fold rows (columns criterion,
    pruned, net, fold, stage before|after, parameters, size_mib, size_mb, latency_ms,
    accuracy): mean over folds, the relative change (after - before) / before of the first
    four, and accuracy as a difference in points."""
    out = []
    for (criterion, pruned), part in rows.groupby(["criterion", "pruned"], sort=False):
        mean = part.groupby("stage")[
            ["parameters", "size_mib", "size_mb", "latency_ms", "accuracy"]
        ].mean()
        before, after = mean.loc["before"], mean.loc["after"]
        net = part[part.stage == "after"].net.iloc[0]  # <criterion>, or <criterion>_near
        for quantity in ("parameters", "size_mib", "size_mb", "latency_ms"):
            out.append(
                {
                    "criterion": criterion,
                    "pruned": pruned,
                    "net": net,
                    "quantity": quantity,
                    "before": before[quantity],
                    "after": after[quantity],
                    "change": (after[quantity] - before[quantity]) / before[quantity],
                }
            )
        out.append(
            {
                "criterion": criterion,
                "pruned": pruned,
                "net": net,
                "quantity": "accuracy_pct",
                "before": 100 * before.accuracy,
                "after": 100 * after.accuracy,
                "change": 100 * (after.accuracy - before.accuracy),
            }
        )
    return pd.DataFrame(out)


def best_net(folds: pd.DataFrame, register: str) -> tuple[str, str]:
    """The criterion and pruned net (`register`, or budget where no criterion has one of that
    kind) that gets registered, by validation only: of the budget nets the most accurate, of the
    near nets (all near the parent's accuracy) the smallest; then the faster."""
    after = folds[folds.stage == "after"]
    kind = register if (after.pruned == register).any() else "budget"
    mean = (
        after[after.pruned == kind]
        .groupby("criterion", sort=False)[["val_acc", "parameters", "latency_ms"]]
        .mean()
    )
    order = ["parameters", "neg", "latency_ms"] if kind == "near" else ["neg", "latency_ms"]
    return str(mean.assign(neg=-mean.val_acc).sort_values(order).index[0]), kind


def table5_metrics(folds: pd.DataFrame, best: str, kind: str) -> dict[str, Any]:
    """Per net (unpruned, each criterion's budget net under its name, its near net as
    <criterion>_near): accuracy, macro-F1, parameters, latency (torch; the pruned nets' in ONNX
    Runtime too, with evaluate.onnx), size (and ratio) as means over folds, beside the picked
    criterion and net."""
    out: dict[str, Any] = {"best_criterion": best, "best_net": kind}
    unpruned = folds[folds.stage == "before"].drop_duplicates("fold")
    before = folds[folds.stage == "before"]  # latency measured beside each pruned net
    out["unpruned"] = {
        "accuracy": unpruned.accuracy.mean(),
        "macro_f1": unpruned.macro_f1.mean(),
        "parameters": int(unpruned.parameters.iloc[0]),
        "latency_ms": before.latency_ms.mean(),
        "size_mb": before.size_mb.mean(),
    }
    for net, part in folds[folds.stage == "after"].groupby("net", sort=False):
        out[net] = {
            "accuracy": part.accuracy.mean(),
            "macro_f1": part.macro_f1.mean(),
            "parameters": int(part.parameters.mean()),
            "latency_ms": part.latency_ms.mean(),
            "size_mb": part.size_mb.mean(),
            "ratio": part.ratio.iloc[0],
        }
        if "onnx_latency_ms" in part:  # evaluate.onnx: the same net in ONNX Runtime
            out[net]["onnx_latency_ms"] = part.onnx_latency_ms.mean()
    return out
