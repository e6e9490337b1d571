"""`aerofdc calibrate`: the detector's decision rule chosen again on the user's own aircraft.

A model file's rule (aerofdc.logs.persistence) was chosen on validation flights of the aircraft
it was trained on. Another aircraft, or another recorder, has other noise and dynamics, so the
same net answers fault on more of its fault-free windows. Calibration needs no training and no
fault data: each fault-free log is scored as it is (its false alarms) and again with Table 3's
faults injected by the pipeline's own injector (seeded; its detections and delays), and the rule
of THRESHOLDS x GRID that detects most faults within the user's false-alarm limit is written
into a copy of the model file, with what it was chosen on (`ModelMeta.calibration`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from aerofdc.config import Inject
from aerofdc.data import signals
from aerofdc.data.faults import FAULT_COLUMNS, NO_FAULTS, plan_and_inject
from aerofdc.errors import InputError
from aerofdc.io import sha256_file
from aerofdc.logs.detect import load_detector, scored_spans
from aerofdc.logs.flightlog import FlightLog, LogFile
from aerofdc.logs.persistence import Rule, choose, measure
from aerofdc.nets.modelfile import save_model_file
from aerofdc.sim.simulate import flight_seed


@dataclass(frozen=True)
class Calibration:
    # what the new file's ModelMeta.calibration holds; its "before" and "after" are the rates
    # of the model file's own rule and of the rule chosen, on the logs
    record: dict[str, Any]
    within_limit: bool  # False: no candidate met the limit; the one with fewest false alarms


def with_faults(log: FlightLog, inject: Inject, seed: int) -> tuple[FlightLog, pd.DataFrame]:
    """`log` with one Table 3 fault per whole `inject.block_s` block from its first sample, drawn
    from (seed, "<log name>:faults") as the pipeline's flights are; and the fault table."""
    t0 = float(log.time_s[0])
    table = pd.DataFrame(log.values, columns=list(signals.COLUMNS))
    table.insert(0, signals.TIME_COLUMN, log.time_s - t0)  # the injector's blocks start at 0
    rng = flight_seed(seed, f"{log.path.name}:faults")
    faulty, plan = plan_and_inject(table, inject.block_s, inject.min_duration_s, rng)
    faults = plan[list(FAULT_COLUMNS)].assign(start_s=plan.start_s + t0, end_s=plan.end_s + t0)
    path = Path(f"{log.path} with faults")
    return FlightLog(path, log.time_s, faulty[list(signals.COLUMNS)].to_numpy(), log.gaps), faults


def calibration_spans(
    logs: list[FlightLog], inject: Inject, seed: int
) -> list[tuple[FlightLog, pd.DataFrame]]:
    """Each fault-free log as it is (no faults), then with faults injected (`with_faults`)."""
    spans: list[tuple[FlightLog, pd.DataFrame]] = []
    for log in logs:
        spans += [(log, NO_FAULTS), with_faults(log, inject, seed)]
    return spans


def calibrate(
    model: str,
    logs: list[LogFile],
    out: Path,
    *,
    inject: Inject,
    min_fault_s: float,
    max_false_alarms_per_hour: float,
    seed: int,
) -> Calibration:
    """Choose `model`'s rule on fault-free `logs` (see the module) and write the model with it
    to `out`."""
    if not max_false_alarms_per_hour >= 0:
        raise InputError(f"--max-false-alarms-per-hour {max_false_alarms_per_hour:g}: must be >= 0")
    net, meta = load_detector(model)
    spans = calibration_spans([file.read() for file in logs], inject, seed)
    for file, (log, _), (_, faults) in zip(logs, spans[::2], spans[1::2], strict=True):
        if faults.empty:
            span = log.time_s[-1] - log.time_s[0]
            raise InputError(
                f"{file.path}: spans {span:g} s; calibration injects one fault per "
                f"{inject.block_s:g} s block, so a log needs at least {inject.block_s:g} s"
            )
    scored = scored_spans(net, meta, spans, min_fault_s)
    rule, table = choose(scored, max_false_alarms_per_hour)
    before, after = measure(Rule.of(meta), scored), measure(rule, scored)
    hours = sum(float(lg.time_s[-1] - lg.time_s[0]) for lg, f in spans if f.empty) / 3600
    record = {
        "logs": [{"path": str(f.path), "sha256": sha256_file(f.path)} for f in logs],
        "hours": round(hours, 4),
        "seed": seed,
        "faults_injected": after["faults"],
        "max_false_alarms_per_hour": max_false_alarms_per_hour,
        "replaced": Rule.of(meta).to_dict(),
        "before": _rates(before),
        "after": _rates(after),
    }
    try:
        save_model_file(out, net, meta.replace(persistence=rule.to_dict(), calibration=record))
    except OSError as err:  # a full disk, no permission
        raise InputError(f"{out}: cannot be written: {err.strerror or err}") from None
    within = bool(after["false_alarms_per_hour"] <= max_false_alarms_per_hour)
    return Calibration(record, within)


def _rates(row: dict[str, Any]) -> dict[str, float]:
    """The rule and its measures, as plain floats (JSON, the model file's metadata)."""
    keys = (
        *("k", "n", "threshold", "detection_rate", "median_delay_s", "p90_delay_s"),
        "false_alarms_per_hour",
        *("false_alarms", "fault_free_hours"),  # the fault-free logs' and between faults
    )
    return {key: round(float(row[key]), 4) for key in keys}
