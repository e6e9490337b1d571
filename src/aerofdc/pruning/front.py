"""The size-accuracy front of a criterion's tuning trials, and the search along it for the
prune stage's `near` net, the smallest whose full re-training comes near the parent's accuracy
(the `budget` net, the most accurate trial inside the parameter budget, is the study's)."""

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
    smallest: float, largest: float, passes: Callable[[float], bool], retrains: int
) -> float | None:
    """The highest pruning ratio (the smallest net) in [largest, smallest] found to pass, by
    bisection on the ratio: a smaller net is the less accurate (the trials' front, and the
    fidelity study's full re-trainings, rank the ratios so), so a failing ratio rules out every
    higher one. `smallest` (the budget net's ratio) is asked first and, if it fails, `largest`,
    then up to `retrains` - 1 ratios between the passing and failing ends; None when `largest`
    fails too."""
    if passes(smallest):
        return smallest
    if not passes(largest):
        return None
    passing, failing = largest, smallest
    for _ in range(retrains - 1):
        middle = (passing + failing) / 2
        passing, failing = (middle, failing) if passes(middle) else (passing, middle)
    return passing
