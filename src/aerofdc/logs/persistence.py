"""The detector's persistence rule: a fault is declared once k of the last n windows name it.

A window every second sees 29 s of the previous window again, so one stray answer is rarely
a fault; a k-of-n vote trades a few seconds of delay for far fewer false alarms. The rule is
chosen per model on validation windows of its training flights (`choose`) and stored in the
model file's metadata (`persistence: {k, n}`); `aerofdc detect --k --n` overrides it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

from aerofdc.data.faults import N_CLASSES
from aerofdc.nets.modelfile import ModelMeta

# (k, n) candidates, from the raw answers (1 of 1) to a 9-window vote
GRID = ((1, 1), (2, 2), (2, 3), (3, 3), (3, 4), (3, 5), (4, 5), (4, 6), (5, 5), (5, 7), (7, 9))
MAX_FALSE_ALARMS_PER_HOUR = 1.0  # the product's target on fault-free flight


def rule_of(meta: ModelMeta) -> tuple[int, int]:
    """(k, n) of a model file's metadata; raw window answers (1 of 1) when it holds none."""
    rule = meta.persistence or {}
    return int(rule.get("k", 1)), int(rule.get("n", 1))


def runs(t_end: np.ndarray, stride_s: float) -> np.ndarray:
    """Run id of each window: a new run starts after a gap of more than 1.5 strides."""
    new = np.ones(len(t_end), dtype=bool)
    new[1:] = np.diff(t_end) > 1.5 * stride_s
    return np.cumsum(new)


def declare(case: np.ndarray, run: np.ndarray, k: int, n: int) -> np.ndarray:
    """The declared case per window: the fault case named by at least k of the last n windows of
    its run (the most named; the lower case on a tie), else 0 (no fault)."""
    if not 1 <= k <= n:
        raise ValueError(f"persistence: need 1 <= k <= n, got k={k}, n={n}")
    out = np.zeros(len(case), dtype=np.int64)
    for r in np.unique(run):
        idx = np.flatnonzero(run == r)
        onehot = np.eye(N_CLASSES, dtype=np.int64)[case[idx]]
        counts = np.cumsum(onehot, axis=0)
        counts[n:] -= counts[:-n].copy()  # votes of the last n windows
        counts[:, 0] = 0  # "no fault" is what is left when no fault has k votes
        best = counts.argmax(axis=1)
        out[idx] = np.where(counts[np.arange(len(idx)), best] >= k, best, 0)
    return out


def choose(
    scored: list[tuple[pd.DataFrame, pd.DataFrame]],
    measure: Callable[[pd.DataFrame, pd.DataFrame], tuple[dict[str, Any], pd.DataFrame]],
    stride_s: float,
) -> tuple[dict[str, int], pd.DataFrame]:
    """The rule of GRID that detects most faults with at most MAX_FALSE_ALARMS_PER_HOUR on the
    fault-free windows, then the shortest median delay (if none is within it: fewest false
    alarms). `scored` holds (windows with t_end_s and case, faults) per validation span;
    `measure(windows, faults)` is `detect.log_measures`. Returns {k, n} and one row per rule."""
    rows = []
    for k, n in GRID:
        detected = faults = false_alarms = 0
        hours, delays = 0.0, []
        for windows, span_faults in scored:
            w = windows.assign(
                declared=declare(
                    windows.case.to_numpy(), runs(windows.t_end_s.to_numpy(), stride_s), k, n
                )
            )
            summary, per_fault = measure(w, span_faults)
            detected += summary["detected"]
            faults += summary["faults"]
            false_alarms += summary["false_alarms"]
            hours += summary["fault_free_hours"]
            delays += per_fault.delay_s.dropna().tolist()
        rows.append(
            {
                "k": k,
                "n": n,
                "faults": faults,
                "detected": detected,
                "detection_rate": detected / faults if faults else float("nan"),
                "median_delay_s": float(np.median(delays)) if delays else float("nan"),
                "false_alarms": false_alarms,
                "fault_free_hours": hours,
                "false_alarms_per_hour": false_alarms / hours if hours else float("nan"),
            }
        )
    table = pd.DataFrame(rows)
    within = table[table.false_alarms_per_hour <= MAX_FALSE_ALARMS_PER_HOUR]
    if len(within):
        best = within.sort_values(
            ["detection_rate", "median_delay_s"], ascending=[False, True]
        ).iloc[0]
    else:
        best = table.sort_values(
            ["false_alarms_per_hour", "detection_rate"], ascending=[True, False]
        ).iloc[0]
    table["chosen"] = (table.k == best.k) & (table.n == best.n)
    return {"k": int(best.k), "n": int(best.n)}, table
