"""The flight-log detector (aerofdc.logs.detect) on flights flown again (aerofdc.sim.fresh):
one row of measures per flight, the net run a window every second with its decision rule; and,
for an aircraft the net never saw, one row per decision rule it could be given."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from torch import nn

from aerofdc.data import signals
from aerofdc.data.faults import NO_FAULTS
from aerofdc.logs.detect import PROB_COLUMNS, STRIDE_S, classify_log, log_measures
from aerofdc.logs.flightlog import FlightLog
from aerofdc.logs.persistence import Rule, runs
from aerofdc.nets.modelfile import ModelMeta
from aerofdc.sim.fresh import Flown


def as_log(flown: Flown) -> FlightLog:
    """The flight as a checked flight log would read (no gaps)."""
    table = flown.table
    return FlightLog(
        Path(flown.name),
        table[signals.TIME_COLUMN].to_numpy(),
        table[list(signals.COLUMNS)].to_numpy(),
        [],
    )


def detector_rows(
    net: nn.Module, meta: ModelMeta, model: str, flights: list[Flown], min_fault_s: float
) -> pd.DataFrame:
    """Per flight with faults: windows, window accuracy, macro-F1, faults detected, delays,
    false alarms, isolation, windows per second and per-class F1; `model` names the net."""
    rows = []
    for flown in flights:
        windows_table, rate = classify_log(as_log(flown), net, meta)
        summary, _ = log_measures(windows_table, flown.plan, min_fault_s=min_fault_s)
        f1 = {f"f1 {c}": v for c, v in summary.pop("per_class_f1").items()}
        rows.append(
            {
                "flight": flown.name,
                "aircraft": flown.aircraft,
                "model": model,
                **summary,
                "windows_per_s": rate,
                **f1,
            }
        )
    return pd.DataFrame(rows)


def clean_rows(net: nn.Module, meta: ModelMeta, flights: list[Flown]) -> pd.DataFrame:
    """Per fault-free flight: hours, false alarms (the decision rule's persistence included),
    false alarms per hour, and the share of windows that name a fault."""
    rows = []
    for flown in flights:
        windows_table, _ = classify_log(as_log(flown), net, meta)
        summary, _ = log_measures(windows_table, flown.plan)
        rows.append(
            {
                "flight": flown.name,
                "aircraft": flown.aircraft,
                "hours": summary["fault_free_hours"],
                "false_alarms": summary["false_alarms"],
                "false_alarms_per_hour": summary["false_alarms_per_hour"],
                "window_false_alarm_rate": float((windows_table.case != 0).mean()),
            }
        )
    return pd.DataFrame(rows)


def split_fault_free(
    flights: list[Flown], minutes: float
) -> tuple[list[FlightLog], list[FlightLog]]:
    """An aircraft's fault-free flights cut in two: their first `minutes` in all (shared among
    them, at most half of each) to calibrate a rule on, and the rest of each to measure its
    false alarms on. The parts share no sample, so no window of one is in the other."""
    first: list[FlightLog] = []
    rest: list[FlightLog] = []
    for flown in flights:
        log = as_log(flown)
        t = log.time_s
        cut = t[0] + min(minutes * 60 / len(flights), (t[-1] - t[0]) / 2)
        for part, inside in ((first, t <= cut), (rest, t > cut)):
            where = "first" if part is first else "rest"
            name = Path(f"{flown.name} fault-free, {where} {(cut - t[0]) / 60:.0f} min")
            part.append(FlightLog(name, t[inside], log.values[inside], []))
    return first, rest


def _under(rule: Rule, windows: pd.DataFrame) -> pd.DataFrame:
    """Windows classified with the plain rule, their answers and declared faults under `rule`."""
    case = rule.answers(windows[list(PROB_COLUMNS)].to_numpy())
    declared = rule.declare(case, runs(windows.t_end_s.to_numpy(), STRIDE_S))
    return windows.assign(case=case, declared=declared)


def unseen_rows(
    net: nn.Module,
    meta: ModelMeta,
    rules: dict[str, Rule],
    fresh: list[Flown],
    fault_free: list[FlightLog],
    min_fault_s: float,
) -> pd.DataFrame:
    """One row per named rule: the net under it on an aircraft's fresh flights (window
    accuracy, faults detected, median and 90th-percentile delay) and on fault-free flight of
    it (false alarms per hour)."""
    faulty = [(classify_log(as_log(f), net, meta, Rule())[0], f.plan) for f in fresh]
    clean = [classify_log(log, net, meta, Rule())[0] for log in fault_free]
    rows = []
    for step, rule in rules.items():
        correct = windows = detected = faults = false_alarms = 0
        hours, delays = 0.0, []
        for table, plan in faulty:
            summary, per_fault = log_measures(_under(rule, table), plan, min_fault_s=min_fault_s)
            correct += round(summary["window_accuracy"] * summary["windows"])
            windows += summary["windows"]
            detected += summary["detected"]
            faults += summary["faults"]
            delays += per_fault.delay_s.dropna().tolist()
        for table in clean:
            summary, _ = log_measures(_under(rule, table), NO_FAULTS)
            false_alarms += summary["false_alarms"]
            hours += summary["fault_free_hours"]
        rows.append(
            {
                "step": step,
                **rule.to_dict(),
                "windows": windows,
                "window_accuracy": correct / windows,
                "faults": faults,
                "detected": detected,
                "detection_rate": detected / faults if faults else float("nan"),
                "median_delay_s": float(np.median(delays)) if delays else float("nan"),
                "p90_delay_s": float(np.percentile(delays, 90)) if delays else float("nan"),
                "fault_free_hours": hours,
                "false_alarms": false_alarms,
                "false_alarms_per_hour": false_alarms / hours if hours else float("nan"),
            }
        )
    return pd.DataFrame(rows)
