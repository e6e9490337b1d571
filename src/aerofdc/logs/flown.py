"""The flight-log detector (aerofdc.logs.detect) on flights flown again (aerofdc.sim.fresh):
one row of measures per flight, the net run a window every second with its decision rule."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from torch import nn

from aerofdc.data import signals
from aerofdc.logs.detect import classify_log, log_measures
from aerofdc.logs.flightlog import FlightLog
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
