"""The detector's decision rule: a window names a fault only when the net is sure enough of it,
and a fault is declared once k of the last n windows name it.

A window every second sees 29 s of the previous window again, so one stray answer is rarely
a fault, and neither is an answer the net gives with little confidence. The `threshold` turns
a window's fault answer into "no fault" when its probability of some fault, 1 - p(no fault),
falls below it; the k-of-n vote then trades a few seconds of delay for fewer false alarms.
The rule is chosen per model on validation windows of its training flights (`choose`) and
stored in the model file's metadata (`persistence: {k, n, threshold}`); `aerofdc detect --k
--n --threshold` overrides it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from aerofdc.data.faults import N_CLASSES
from aerofdc.nets.modelfile import ModelMeta

# (k, n) candidates, from the raw answers (1 of 1) to a 9-window vote
GRID = ((1, 1), (2, 2), (2, 3), (3, 3), (3, 4), (3, 5), (4, 5), (4, 6), (5, 5), (5, 7), (7, 9))
# P(fault) thresholds: none (the net's plain answers), then 0.80 to 0.98 by 0.02, then 0.99 and
# 0.995. On the cpu profile's l1 net the coarser 0.8, 0.9, 0.95, 0.98 chose 0.90 (94.5 % of the
# fresh flights' faults detected, 1.2 false alarms per fault-free hour), where 0.88 is within the
# limit too (96.2 %, 1.7 per hour). The random budget net's false alarms are confident ones: no
# rule up to 0.98 met the limit on validation (5 of 5 at 0.98: 1.6 per hour), 0.99 does (0.7,
# median delay 7.8 s against 7.6). A CUSUM on each case's probability traded delay for false
# alarms no better than the votes did there (the note of 2026-12-24), and is not a candidate.
THRESHOLDS = (0.0, *(round(0.80 + 0.02 * i, 2) for i in range(10)), 0.99, 0.995)
MAX_FALSE_ALARMS_PER_HOUR = 1.0  # the product's target on fault-free flight


@dataclass(frozen=True)
class Rule:
    """k of the last n windows name the fault; a window names one only when its P(fault) is at
    least `threshold` (0: the net's answer as it is)."""

    k: int = 1
    n: int = 1
    threshold: float = 0.0

    def __post_init__(self) -> None:
        if not 1 <= self.k <= self.n:
            raise ValueError(f"persistence: need 1 <= k <= n, got k={self.k}, n={self.n}")
        if not 0.0 <= self.threshold < 1.0:
            raise ValueError(f"persistence: need 0 <= threshold < 1, got {self.threshold}")

    @classmethod
    def of(cls, meta: ModelMeta) -> Rule:
        """A model file's rule; the raw window answers (1 of 1, no threshold) when it holds none
        (files older than the threshold hold only k and n)."""
        rule = meta.persistence or {}
        return cls(int(rule.get("k", 1)), int(rule.get("n", 1)), float(rule.get("threshold", 0)))

    def to_dict(self) -> dict[str, float]:
        return {"k": self.k, "n": self.n, "threshold": self.threshold}

    def answers(self, probs: np.ndarray) -> np.ndarray:
        """Each window's answer [N] from its class probabilities [N, 10]: the most probable
        class, or no fault (0) where the probability of some fault is below the threshold."""
        case = probs.argmax(axis=1)
        return np.where((case > 0) & (1.0 - probs[:, 0] < self.threshold), 0, case)

    def declare(self, case: np.ndarray, run: np.ndarray) -> np.ndarray:
        return declare(case, run, self.k, self.n)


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


# A scored validation span: its windows' class probabilities [N, 10], their run ids, and the
# function that measures declared faults [N] against the span's truth (detect.alarm_measures)
Span = tuple[np.ndarray, np.ndarray, Callable[[np.ndarray], tuple[dict[str, Any], pd.DataFrame]]]


def measure(rule: Rule, spans: list[Span]) -> dict[str, Any]:
    """`rule` over every span: faults detected, median and 90th-percentile delay, false alarms
    per fault-free hour."""
    detected = faults = false_alarms = 0
    hours, delays = 0.0, []
    for probs, run, measures in spans:
        summary, per_fault = measures(rule.declare(rule.answers(probs), run))
        detected += summary["detected"]
        faults += summary["faults"]
        false_alarms += summary["false_alarms"]
        hours += summary["fault_free_hours"]
        delays += per_fault.delay_s.dropna().tolist()
    return {
        "threshold": rule.threshold,
        "k": rule.k,
        "n": rule.n,
        "faults": faults,
        "detected": detected,
        "detection_rate": detected / faults if faults else float("nan"),
        "median_delay_s": float(np.median(delays)) if delays else float("nan"),
        "p90_delay_s": float(np.percentile(delays, 90)) if delays else float("nan"),
        "false_alarms": false_alarms,
        "fault_free_hours": hours,
        "false_alarms_per_hour": false_alarms / hours if hours else float("nan"),
    }


def choose(
    spans: list[Span], max_false_alarms_per_hour: float = MAX_FALSE_ALARMS_PER_HOUR
) -> tuple[Rule, pd.DataFrame]:
    """The rule of THRESHOLDS x GRID that detects most faults with at most
    `max_false_alarms_per_hour` on the fault-free windows, then the shortest median delay, then
    the fewest false alarms, then the lowest threshold (if none is within the limit: fewest false
    alarms). Returns the rule and one row per candidate."""
    rows = [measure(Rule(k, n, threshold), spans) for threshold in THRESHOLDS for k, n in GRID]
    table = pd.DataFrame(rows)
    within = table[table.false_alarms_per_hour <= max_false_alarms_per_hour]
    if len(within):
        order = ["detection_rate", "median_delay_s", "false_alarms_per_hour", "threshold"]
        up = [False, True, True, True]
        best = within.sort_values(order, ascending=up, kind="stable").iloc[0]
    else:
        order = ["false_alarms_per_hour", "detection_rate"]
        best = table.sort_values(order, ascending=[True, False], kind="stable").iloc[0]
    table["chosen"] = best.name == table.index
    return Rule(int(best.k), int(best.n), float(best.threshold)), table
