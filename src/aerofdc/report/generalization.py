"""The generalize stage's report: reports/generalization.md from its five tables (splits, fresh
flights, the detector on fresh and on fault-free flights, the detector on an aircraft it never
saw under three decision rules), and its DVC metrics."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from aerofdc.report.markdown import table

SPLIT_HEADER = (
    *("split", "test aircraft", "model", "test windows", "accuracy", "macro-F1"),
    *("accuracy without fully covered drifts", "majority rate"),
)
FRESH_HEADER = (
    *("model", "windows", "accuracy", "macro-F1", "accuracy without fully covered drifts"),
    "majority rate",
)
DETECTOR_HEADER = (
    *("flight", "aircraft", "model", "windows", "window accuracy", "macro-F1"),
    *("faults detected", "median delay [s]", "p90 delay [s]", "false alarms per fault-free hour"),
    *("isolation accuracy", "windows/s"),
)
CLEAN_HEADER = (
    *("flight", "aircraft", "hours", "false alarms", "false alarms per hour"),
    "windows naming a fault",
)
UNSEEN_HEADER = (
    *("left-out aircraft", "decision rule", "k of n", "P(fault) threshold", "window accuracy"),
    *("faults detected", "median delay [s]", "p90 delay [s]"),
    "false alarms per fault-free hour (hours)",
)


DETECTOR_NOTE = (
    "The best pruned net on every fresh flight, then each leave-one-aircraft-out VGG16-FDC on the "
    "fresh flights of the aircraft it never saw."
)

UNSEEN_NOTE = (
    "Each leave-one-aircraft-out VGG16-FDC on the fresh flights of the aircraft it never saw: "
    "its plain answers; the rule chosen on its own validation windows (of the other aircraft), "
    "as prune chooses the pruned nets'; and the rule chosen again as `aerofdc calibrate` does, "
    "on the first `generalize.calibrate_minutes` of the aircraft's fault-free flights (as flown "
    "and with faults injected; no training). False alarms are counted on the rest of those "
    "fault-free flights, which no rule was chosen on."
)


def _pct(x: float) -> str:
    return f"{100 * x:.2f}"


def markdown(
    splits: pd.DataFrame,
    fresh: pd.DataFrame,
    detector: pd.DataFrame,
    clean: pd.DataFrame,
    unseen: pd.DataFrame,
    header: str,
) -> str:
    split_rows = [
        [r.split, r.test_aircraft, r.model, str(r.test_windows), _pct(r.accuracy)]
        + [f"{r.macro_f1:.3f}", _pct(r.accuracy_without_fully_covered), _pct(r.majority_rate)]
        for r in splits.itertuples()
    ]
    fresh_rows = [
        [r.model, str(r.test_windows), _pct(r.accuracy), f"{r.macro_f1:.3f}"]
        + [_pct(r.accuracy_without_fully_covered), _pct(r.majority_rate)]
        for r in fresh.itertuples()
    ]
    detector_rows = [
        [r.flight, r.aircraft, r.model, str(r.windows), _pct(r.window_accuracy)]
        + [f"{r.macro_f1:.3f}", f"{r.detected}/{r.faults}", f"{r.median_delay_s:.1f}"]
        + [f"{r.p90_delay_s:.1f}", f"{r.false_alarms_per_hour:.1f}", f"{r.isolation_accuracy:.3f}"]
        + [f"{r.windows_per_s:,.0f}"]
        for r in detector.itertuples()
    ]
    clean_rows = [
        [r.flight, r.aircraft, f"{r.hours:.2f}", str(r.false_alarms)]
        + [f"{r.false_alarms_per_hour:.2f}", f"{_pct(r.window_false_alarm_rate)} %"]
        for r in clean.itertuples()
    ]
    unseen_rows = [
        [r.aircraft, r.step, f"{r.k:.0f} of {r.n:.0f}", f"{r.threshold:.2f}"]
        + [_pct(r.window_accuracy), f"{r.detected}/{r.faults}", f"{r.median_delay_s:.1f}"]
        + [f"{r.p90_delay_s:.1f}", f"{r.false_alarms_per_hour:.1f} ({r.fault_free_hours:.2f})"]
        for r in unseen.itertuples()
    ]
    lines = [
        header,
        "",
        "## Splits (test part of each; accuracy in %)",
        "",
        *table(SPLIT_HEADER, split_rows),
        "",
        "## Fresh flights (new seeds of every flight; models of the random split)",
        "",
        *table(FRESH_HEADER, fresh_rows),
        "",
        "## The flight-log detector on the fresh flights (a window every second)",
        "",
        DETECTOR_NOTE,
        "",
        *table(DETECTOR_HEADER, detector_rows),
        "",
        "## The detector on fault-free flights (every flight flown again, no fault injected)",
        "",
        *table(CLEAN_HEADER, clean_rows),
        "",
        "## On an aircraft the net never saw: the decision rule chosen three ways",
        "",
        UNSEEN_NOTE,
        "",
        *table(UNSEEN_HEADER, unseen_rows),
    ]
    return "\n".join(lines) + "\n"


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def metrics(
    splits: pd.DataFrame,
    fresh: pd.DataFrame,
    detector: pd.DataFrame,
    clean: pd.DataFrame,
    unseen: pd.DataFrame,
) -> dict[str, Any]:
    """Accuracy and macro-F1 of each split x model (the mean over leave-one-aircraft-out's
    folds) and of each model on the fresh flights; the best pruned net's detector measures
    (its rows come first in `detector`); false alarms on the fault-free flights."""
    out: dict[str, Any] = {}
    for (split, model), part in splits.groupby(["split", "model"], sort=False):
        out[f"{split}/{model}"] = {
            "accuracy": _finite(part.accuracy.mean()),
            "macro_f1": _finite(part.macro_f1.mean()),
        }
    for r in fresh.itertuples():
        out[f"fresh/{r.model}"] = {
            "accuracy": _finite(r.accuracy),
            "macro_f1": _finite(r.macro_f1),
        }
    best = detector[detector.model == detector.model.iloc[0]]
    out["detector"] = {
        "detection_rate": _finite(best.detected.sum() / max(best.faults.sum(), 1)),
        "median_delay_s": _finite(best.median_delay_s.median()),
        "p90_delay_s": _finite(best.p90_delay_s.median()),
        "false_alarms_per_hour": _finite(best.false_alarms.sum() / best.fault_free_hours.sum())
        if best.fault_free_hours.sum()
        else None,
        "windows_per_s": _finite(best.windows_per_s.median()),
    }
    out["fault_free"] = {
        "hours": float(clean.hours.sum()),
        "false_alarms": int(clean.false_alarms.sum()),
        "false_alarms_per_hour": float(clean.false_alarms.sum() / clean.hours.sum()),
    }
    for step, part in unseen.groupby("step", sort=False) if len(unseen) else ():
        out[f"unseen/{step}"] = {  # pooled over the left-out aircraft; the worst aircraft's
            "window_accuracy": _finite(
                (part.window_accuracy * part.windows).sum() / part.windows.sum()
            ),
            "detection_rate": _finite(part.detected.sum() / max(part.faults.sum(), 1)),
            "false_alarms_per_hour": _finite(part.false_alarms.sum() / part.fault_free_hours.sum()),
            "worst_false_alarms_per_hour": _finite(part.false_alarms_per_hour.max()),
        }
    return out
