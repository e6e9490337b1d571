"""Sensor faults on a flight log: which sensor failed, when, and how soon we would have known.

`classify_log` slides the 30 s window every second over a checked log (aerofdc.logs.flightlog),
stacks and normalises each window with the stack stage's own functions (`sample_windows`
interpolates at the 1 Hz column times, i.e. resamples to 1 Hz; `normalise_rows`) and
classifies it with a model file or an MLflow model; the decision rule (aerofdc.logs.persistence:
a P(fault) threshold, then k of n windows) turns class probabilities into window answers
(`case`) and those into declared faults (`declared`). `episodes`
turns declared faults into fault episodes; `log_measures` scores them against a log's true
per-sample labels.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Iterator
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import nn

from aerofdc.artifacts import Artifacts
from aerofdc.data.faults import CLASS_NAMES, FAULT_CASES, FAULT_COLUMNS, N_CLASSES, NO_FAULTS
from aerofdc.data.sdi import WINDOW_S, label_windows, normalise_rows, sample_windows, window_ends
from aerofdc.errors import InputError
from aerofdc.logs.flightlog import FlightLog, LogFile
from aerofdc.logs.persistence import Rule, Span, choose, runs
from aerofdc.nets.evaluate import predict, scores
from aerofdc.nets.modelfile import ModelMeta, load_model_file

STRIDE_S = 1.0
PROB_COLUMNS = tuple(f"p{c}" for c in range(N_CLASSES))


def default_model(art: Artifacts | None = None) -> str:
    """The best pruned net's file, as evaluate named it (the file its registry entry carries)."""
    best = (art or Artifacts.default()).best_model
    if not best.is_file():
        raise InputError(
            f"{best}: missing, so there is no default model; pass --model FILE or URI, "
            "or run the pipeline (make run)"
        )
    return json.loads(best.read_text())["pruned"]


def load_detector(model: str) -> tuple[nn.Module, ModelMeta]:
    """(net, metadata) from a model file (aerofdc.nets.modelfile) or an MLflow model URI
    (`models:/aerofdc-vgg16-fdc@best`, `runs:/<id>/model`) of the registry's pyfunc."""
    if ":/" in model:
        import mlflow

        from aerofdc.tracking import configured_tracking, setup

        tracking = configured_tracking()  # the store the pipeline wrote (./params.yaml's)
        setup(tracking.uri, tracking.experiment)
        try:
            wrapped = mlflow.pyfunc.load_model(model).unwrap_python_model()
        except mlflow.exceptions.MlflowException as err:
            raise InputError(
                f"{model}: cannot be loaded from MLflow: {str(err).splitlines()[0]}"
            ) from None
        return wrapped.net, wrapped.meta
    path = Path(model)
    if not path.is_file():
        raise InputError(f"{path}: model file not found")
    try:
        return load_model_file(path)
    except ValueError as err:  # not a model file, a foreign pickle, weights of other widths
        raise InputError(str(err)) from None


def piece_windows(
    pieces: Iterable[FlightLog],
    gaps: list[tuple[float, float]],
    window_s: float = WINDOW_S,
    stride_s: float = STRIDE_S,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(t_end [N], SDIs [N, 15, 31]) of the windows of a log given as consecutive pieces, a
    piece's windows as soon as it is read (the samples the next window still needs are carried
    over), except those containing one of the log's `gaps`. Window ends lie on one grid from
    the log's first sample, as they would over the whole log."""
    carry: FlightLog | None = None
    t0, emitted = 0.0, 0
    for piece in pieces:
        if carry is None:
            t, values, t0 = piece.time_s, piece.values, float(piece.time_s[0])
        else:
            t = np.concatenate([carry.time_s, piece.time_s])
            values = np.concatenate([carry.values, piece.values])
        t_end = window_ends(t0, t[-1], window_s, stride_s)[emitted:]
        emitted += len(t_end)
        keep = np.ones(len(t_end), dtype=bool)
        for start, end in gaps:
            keep &= ~((t_end - window_s < end) & (t_end > start))
        if keep.any():
            yield t_end[keep], normalise_rows(sample_windows(t, values, t_end[keep], window_s))
        oldest = t0 + emitted * stride_s  # the next window's first column: t_end - window_s
        first = max(0, int(np.searchsorted(t, oldest, side="right")) - 1)
        carry = FlightLog(piece.path, t[first:], values[first:], [])


def log_windows(
    log: FlightLog, window_s: float = WINDOW_S, stride_s: float = STRIDE_S
) -> tuple[np.ndarray, np.ndarray]:
    """(t_end [N], SDIs [N, 15, 31]) of every window, except those containing a reported gap."""
    found = list(piece_windows([log], log.gaps, window_s, stride_s))
    if not found:
        raise InputError(f"{log.path}: no {window_s:g} s window without a gap")
    return found[0]


def classify_log(
    log: FlightLog | LogFile,
    net: nn.Module,
    meta: ModelMeta,
    rule: Rule | None = None,
) -> tuple[pd.DataFrame, float]:
    """One row per window (t_end_s; case: the window's answer and declared: the fault declared,
    both under the decision rule `rule`, by default the model's; p0..p9) and the windows per
    second processed (reading a LogFile's pieces, stacking and classification together, on
    this machine). A LogFile is read a piece at a time: memory does not grow with its length,
    only the table returned does (a row per window, about 100 bytes)."""
    started = time.perf_counter()
    pieces = log.pieces() if isinstance(log, LogFile) else [log]
    ends, probs_parts = [], []
    with torch.inference_mode():
        for t_end, sdi in piece_windows(pieces, log.gaps):
            ends.append(t_end)
            probs_parts.append(predict(net, meta, sdi))
    if not ends:
        raise InputError(f"{log.path}: no {WINDOW_S:g} s window without a gap")
    t_end, probs = np.concatenate(ends), np.concatenate(probs_parts)
    rate = len(t_end) / (time.perf_counter() - started)
    rule = rule or Rule.of(meta)
    case = rule.answers(probs)
    table = pd.DataFrame(
        {"t_end_s": t_end, "case": case, "declared": rule.declare(case, runs(t_end, STRIDE_S))}
    )
    for c, name in enumerate(PROB_COLUMNS):
        table[name] = probs[:, c]
    return table, rate


def declared(windows: pd.DataFrame) -> np.ndarray:
    """The declared fault per window (the window answers where no rule was applied)."""
    return (windows.declared if "declared" in windows else windows.case).to_numpy()


def episodes(windows: pd.DataFrame) -> pd.DataFrame:
    """Runs of consecutive windows declaring the same fault: case, name, sensors, the end times
    of the first and last window of the run (start_s, end_s), and its length in windows."""
    case = declared(windows)
    t = windows.t_end_s.to_numpy()
    new_run = np.ones(len(case), dtype=bool)
    new_run[1:] = (case[1:] != case[:-1]) | (np.diff(t) > STRIDE_S * 1.5)
    run = np.cumsum(new_run)
    rows = []
    for _, idx in pd.Series(np.arange(len(case))).groupby(run):
        c = int(case[idx.iloc[0]])
        if c:
            rows.append(
                {
                    "case": c,
                    "name": CLASS_NAMES[c],
                    "sensors": ",".join(FAULT_CASES[c].sensors),
                    "start_s": float(t[idx.iloc[0]]),
                    "end_s": float(t[idx.iloc[-1]]),
                    "windows": len(idx),
                }
            )
    return pd.DataFrame(rows, columns=["case", "name", "sensors", "start_s", "end_s", "windows"])


def read_labels(path: Path) -> pd.DataFrame:
    """The fault table (fault_id, case, start_s, end_s) of a per-sample labels file
    (time_s, case, fault_id; as `aerofdc simulate-log` writes it); end_s is exclusive."""
    if not path.is_file():
        raise InputError(f"{path}: labels file not found")
    try:
        labels = pd.read_csv(path)
    except (ValueError, pd.errors.ParserError) as err:  # empty, binary, ragged
        raise InputError(f"{path}: cannot be read as csv: {str(err).splitlines()[0]}") from None
    for column in ("time_s", "case", "fault_id"):
        if column not in labels:
            raise InputError(
                f"{path}: column {column} missing; a labels file has time_s, case, fault_id"
            )
        if not pd.api.types.is_numeric_dtype(labels[column]) or labels[column].isna().any():
            raise InputError(f"{path}: column {column}: every cell must be a number")
    t = labels.time_s.to_numpy(dtype=np.float64)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    faulty = labels[labels.fault_id >= 0]
    grouped = faulty.groupby("fault_id")
    return pd.DataFrame(
        {
            "fault_id": grouped.size().index,
            "case": grouped.case.first().to_numpy(),
            "start_s": grouped.time_s.min().to_numpy(),
            "end_s": grouped.time_s.max().to_numpy() + dt,
        }
    )


def _sensor_set(case: int) -> tuple[str, ...]:
    return FAULT_CASES[case].sensors if case else ()


def log_measures(
    windows: pd.DataFrame,
    faults: pd.DataFrame,
    *,
    window_s: float = WINDOW_S,
    min_fault_s: float = 2.0,
) -> tuple[dict[str, Any], pd.DataFrame]:
    """Measures of a log's window answers against its fault table.

    Truth per window is the stack stage's label rule (`label_windows`). Returns the summary
    (window accuracy, macro-F1, per-class F1 and isolation accuracy of the window answers;
    then `alarm_measures` of the declared faults) and one row per fault episode.
    """
    t_end = windows.t_end_s.to_numpy()
    predicted = windows.case.to_numpy()
    truth = label_windows(t_end, faults, window_s, min_fault_s)
    s = scores(truth.case.to_numpy(), predicted)
    named_fault = (truth.case.to_numpy() > 0) & (predicted > 0)
    isolated = [
        _sensor_set(int(a)) == _sensor_set(int(b))
        for a, b in zip(truth.case.to_numpy()[named_fault], predicted[named_fault], strict=True)
    ]
    alarms, per_fault = alarm_measures(
        declared(windows), t_end=t_end, truth=truth, faults=faults, window_s=window_s
    )
    summary = {
        "windows": len(t_end),
        "window_accuracy": s["accuracy"],
        "macro_f1": s["macro_f1"],
        "per_class_f1": {
            CLASS_NAMES[r.cls]: float(r.f1)
            for r in s["per_class"].rename(columns={"class": "cls"}).itertuples()
        },
        **alarms,
        "isolation_accuracy": float(np.mean(isolated)) if isolated else float("nan"),
    }
    return summary, per_fault


def alarm_measures(
    alarms: np.ndarray,
    *,
    t_end: np.ndarray,
    truth: pd.DataFrame,
    faults: pd.DataFrame,
    window_s: float = WINDOW_S,
) -> tuple[dict[str, Any], pd.DataFrame]:
    """Measures of the declared faults `alarms` [N] of windows ending at `t_end` against their
    truth (`label_windows`) and fault table: episodes detected, median, 90th-percentile and max
    detection delay, false alarms per fault-free flight hour; and one row per fault episode
    (detected, delay_s from onset to the first window declaring the right case)."""
    rows = []
    for f in faults.itertuples():
        near = (t_end >= f.start_s) & (t_end - window_s < f.end_s)
        hits = np.flatnonzero(near & (alarms == f.case))
        rows.append(
            {
                "fault_id": f.fault_id,
                "case": int(f.case),
                "name": CLASS_NAMES[int(f.case)],
                "start_s": f.start_s,
                "end_s": f.end_s,
                "detected": len(hits) > 0,
                "delay_s": float(t_end[hits[0]] - f.start_s) if len(hits) else float("nan"),
            }
        )
    per_fault = pd.DataFrame(
        rows, columns=["fault_id", "case", "name", "start_s", "end_s", "detected", "delay_s"]
    )
    clean = (truth.case.to_numpy() == 0) & ~truth.faulty_unlabelled.to_numpy()
    alarm = clean & (alarms != 0)
    alarm_starts = alarm & ~np.concatenate([[False], alarm[:-1] & clean[:-1]])
    clean_hours = clean.sum() * STRIDE_S / 3600.0
    found = per_fault.detected.any()
    summary = {
        "faults": len(per_fault),
        "detected": int(per_fault.detected.sum()),
        "detection_rate": float(per_fault.detected.mean()) if len(per_fault) else float("nan"),
        "median_delay_s": float(per_fault.delay_s.median()) if found else float("nan"),
        "p90_delay_s": float(per_fault.delay_s.quantile(0.9)) if found else float("nan"),
        "max_delay_s": float(per_fault.delay_s.max()) if found else float("nan"),
        "fault_free_hours": clean_hours,
        "false_alarms": int(alarm_starts.sum()),
        "false_alarms_per_hour": float(alarm_starts.sum() / clean_hours)
        if clean_hours
        else float("nan"),
    }
    return summary, per_fault


def validation_spans(
    art: Artifacts, splitter: str = "grouped", fold: int = 0, folds: Path | None = None
) -> list[tuple[FlightLog, pd.DataFrame]]:
    """The validation part of fold `fold` of `splitter` in the folds table `folds` (the
    pipeline's by default; whole 300 s segments for `grouped`) as
    flight-log stretches of the training flights, each with the flight's faults overlapping
    it, and each stretch again as simulated, before the faults were injected (no faults): what
    a detector's decision rule is chosen on, never the flights it is scored on. The fault-free
    stretches give the false-alarm rate hours of flight to be measured on, where the gaps
    between faults alone give about 1 hour (a single false alarm would then exceed 1 per
    hour)."""
    from aerofdc.data.datamodule import read_folds
    from aerofdc.data.folds import windows as fold_windows
    from aerofdc.data.signals import COLUMNS, TIME_COLUMN

    meta = pd.read_parquet(art.sdi / "meta.parquet")
    table = read_folds(folds or art.folds, len(meta))
    val = meta.iloc[fold_windows(table, splitter, fold, "val")]
    faults = pd.read_parquet(art.injected / "faults.parquet")
    out = []
    for flight, part in val.groupby("flight"):
        samples = {}
        for kind, folder in (("faulty", art.injected), ("fault-free", art.flights)):
            if not (folder / f"{flight}.parquet").is_file():
                raise InputError(f"{folder / f'{flight}.parquet'}: missing; run the pipeline")
            samples[kind] = pd.read_parquet(folder / f"{flight}.parquet")
        mine = faults[faults.flight == flight]
        for _, seg in part.groupby("segment"):
            first, last = seg.t_end.min(), seg.t_end.max()
            overlapping = mine[(mine.end_s > first - WINDOW_S) & (mine.start_s < last)]
            for kind, recorded in samples.items():
                t = recorded[TIME_COLUMN].to_numpy()
                inside = (t >= first - WINDOW_S) & (t <= last + 1e-9)
                log = FlightLog(
                    Path(f"{flight}@{first:g}s {kind}"),
                    t[inside],
                    recorded[list(COLUMNS)].to_numpy()[inside],
                    [],
                )
                truth = overlapping if kind == "faulty" else NO_FAULTS
                out.append((log, truth[list(FAULT_COLUMNS)]))
    return out


def scored_spans(
    net: nn.Module, meta: ModelMeta, spans: list[tuple[FlightLog, pd.DataFrame]], min_fault_s: float
) -> list[Span]:
    """Validation `spans` as aerofdc.logs.persistence measures rules on them: each classified
    once and its truth labelled once."""
    scored: list[Span] = []
    for log, faults in spans:
        windows, _ = classify_log(log, net, meta, Rule())
        t_end = windows.t_end_s.to_numpy()
        truth = label_windows(t_end, faults, WINDOW_S, min_fault_s)
        scored.append(
            (
                windows[list(PROB_COLUMNS)].to_numpy(),
                runs(t_end, STRIDE_S),
                partial(alarm_measures, t_end=t_end, truth=truth, faults=faults),
            )
        )
    return scored


def choose_rule(
    net: nn.Module, meta: ModelMeta, spans: list[tuple[FlightLog, pd.DataFrame]], min_fault_s: float
) -> tuple[Rule, pd.DataFrame]:
    """The decision rule for `net` on validation `spans` (aerofdc.logs.persistence.choose)."""
    return choose(scored_spans(net, meta, spans, min_fault_s))
