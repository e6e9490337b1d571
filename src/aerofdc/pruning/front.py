"""The size-accuracy front of a criterion's tuning trials, and the nets the prune stage reads off
it: `budget`, the most accurate trial inside the parameter budget, and `near`, the smallest net
of the front whose full re-training comes near the parent's accuracy."""

from __future__ import annotations

from collections.abc import Callable

import pandas as pd


def on_front(table: pd.DataFrame) -> pd.Series:
    """Whether each trial (columns val_acc, parameters) is on the Pareto front: no other trial is
    at least as accurate and at most as large, and better in one of the two. A trial that only
    repeats an earlier trial's net (column same_net_as set) is not counted twice."""
    repeat = table.same_net_as.notna() if "same_net_as" in table else pd.Series(False, table.index)
    acc, size = table.val_acc.to_numpy(), table.parameters.to_numpy()
    dominated = [
        bool(((acc >= a) & (size <= n) & ((acc > a) | (size < n))).any())
        for a, n in zip(acc, size, strict=True)
    ]
    return ~pd.Series(dominated, index=table.index) & ~repeat


def smallest_passing(
    ratios: list[float], passes: Callable[[float], bool], known: dict[float, bool]
) -> float | None:
    """The first of `ratios` (the front's nets, smallest first) that `passes`, by bisection:
    along the front a larger net is the more accurate, so one failing net rules out every
    smaller one. `known` holds answers already in hand (the budget net's), tried no further;
    None when the largest net fails too."""
    low, high = -1, len(ratios)  # ratios[low] fails, ratios[high] passes (ends: sentinels)
    for i, ratio in enumerate(ratios):
        if ratio in known:
            low, high = (low, min(high, i)) if known[ratio] else (max(low, i), high)
    while high - low > 1:
        middle = (low + high) // 2
        low, high = (low, middle) if passes(ratios[middle]) else (middle, high)
    return ratios[high] if high < len(ratios) else None
