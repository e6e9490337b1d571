"""The evaluate stage's report: reports/pruning.md, Table 5 per criterion."""

from __future__ import annotations

import pandas as pd

# what each pruned net is (config.PRUNED_NETS), as Table 5's headings say it
NET_TITLES = {
    "budget": "the most accurate net inside the parameter budget",
    "near": "the smallest net near the parent's validation accuracy (prune.near_points)",
}


def table5_markdown(table: pd.DataFrame, header: str) -> str:
    labels = {
        "parameters": "Parameters",
        "size_mib": "Size (MiB, 2^20 B)",
        "size_mb": "Size (MB, 10^6 B)",
        "latency_ms": "Time (ms)",
        "accuracy_pct": "Accuracy (%)",
    }
    lines = ["# Pruning (cf. paper Table 5)", "", header, ""]
    for (criterion, pruned), part in table.groupby(["criterion", "pruned"], sort=False):
        lines += [f"## {criterion}: {pruned} net", "", NET_TITLES[pruned] + ".", ""]
        lines += ["| | Before | After | Change |", "|---|---|---|---|"]
        for _, r in part.iterrows():
            fmt = (
                "{:,.0f}"
                if r.quantity == "parameters"
                else "{:.2f}"
                if r.quantity != "latency_ms"
                else "{:.3f}"
            )
            change = (
                f"{r.change:+.2f} points"
                if r.quantity == "accuracy_pct"
                else f"{100 * r.change:+.2f} %"
            )
            lines.append(
                f"| {labels[r.quantity]} | {fmt.format(r.before)} | {fmt.format(r.after)} | "
                f"{change} |"
            )
        lines.append("")
    lines += [
        (
            "Change is (After - Before) / Before, except accuracy: the difference in points, as "
            "the paper's "
            "1.53% is. Accuracy is the mean over the folds' test parts; parameters, size and "
            "time are "
            "the mean over the folds' nets (equal within a criterion)."
        ),
        "",
    ]
    return "\n".join(lines)
