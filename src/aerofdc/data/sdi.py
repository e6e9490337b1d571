"""Stacking sensor data images (SDI): 15 signals x 31 columns per 30 s window.

A window ending at t_end holds each signal of `signals.SIGNALS` at t_end - 30 s, t_end - 29 s,
..., t_end (the paper's 1 Hz down-sampling of a 30 s window, both ends included), one signal per
row and column 0 oldest; each row is then normalised linearly to [0, 1].

`sample_windows` and `normalise_rows` know nothing of faults, so a flight-log detector can
reuse them; `label_windows` and `stack_flight` add the labels from the fault table.
Times are in seconds, signal values in the units of `aerofdc.data.signals`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from aerofdc.config import Config, check
from aerofdc.data import signals
from aerofdc.data.faults import FAULT_CASES

WINDOW_S = 30.0  # the paper's Delta T
N_ROWS = signals.N_SIGNALS  # one row per sensor signal (15)
N_COLUMNS = 31  # 30 s at 1 Hz, both ends included
_TIME_TOL_S = 1e-6  # query times this close outside the samples are rounding, not extrapolation
_EXACT_TOL = 1e-9  # relative tolerance for "exactly on a block boundary"

META_COLUMNS = (
    "aircraft",
    "flight",
    "segment",
    "straddles",
    "t_end",
    "case",
    "fault_id",
    "fault_overlap_s",
    "fault_col_start",
    "fault_col_end",
    "fully_covered",
    "faulty_unlabelled",
)


def fault_region(meta_row: pd.Series) -> np.ndarray:
    """[15, 31] mask of one window's fault: the faulty sensor rows x the columns where it is active.

    `meta_row` is a row of the stack stage's meta table; a fault-free window has an empty mask.
    """
    mask = np.zeros((signals.N_SIGNALS, N_COLUMNS), dtype=bool)
    if meta_row.case > 0 and meta_row.fault_col_start >= 0:
        rows = [signals.row(name) for name in FAULT_CASES[int(meta_row.case)].sensors]
        mask[
            np.ix_(rows, range(int(meta_row.fault_col_start), int(meta_row.fault_col_end) + 1))
        ] = True
    return mask


def window_ends(t_start: float, t_stop: float, window_s: float, stride_s: float) -> np.ndarray:
    """Window end times t_start + window_s + i * stride_s up to t_stop inclusive (s, float64).

    Each value is computed from i rather than by accumulation, so no drift builds up; a last
    end within 1e-9 stride of t_stop counts as reaching it.
    """
    if not stride_s > 0:
        raise ValueError(f"stride_s must be > 0, got {stride_s}")
    if not window_s > 0:
        raise ValueError(f"window_s must be > 0, got {window_s}")
    first = t_start + window_s
    if t_stop < first:
        return np.empty(0, dtype=np.float64)
    n = int(np.floor((t_stop - first) / stride_s + 1e-9)) + 1
    return first + np.arange(n, dtype=np.float64) * stride_s


def column_offsets(window_s: float = WINDOW_S, n_columns: int = N_COLUMNS) -> np.ndarray:
    """Column time minus t_end (s): -window_s for column 0 (oldest) up to 0 for the last."""
    k = np.arange(n_columns - 1, -1, -1, dtype=np.float64)  # k = 30..0 for 31 columns
    return -k * (window_s / (n_columns - 1))


def column_times(
    t_end: np.ndarray, window_s: float = WINDOW_S, n_columns: int = N_COLUMNS
) -> np.ndarray:
    """Sample time of every SDI column, [N, n_columns] (s)."""
    return np.asarray(t_end, dtype=np.float64)[:, None] + column_offsets(window_s, n_columns)


def sample_windows(
    time_s: np.ndarray,
    values: np.ndarray,
    t_end: np.ndarray,
    window_s: float = WINDOW_S,
    n_columns: int = N_COLUMNS,
) -> np.ndarray:
    """Raw (unnormalised) SDIs, float64 [N, 15, n_columns], in the signals' units.

    Column j of window i is the signal at t_end[i] - (n_columns - 1 - j) * window_s /
    (n_columns - 1), linearly interpolated between the two nearest samples. Interpolation,
    never averaging: averaging would wash out the extra-noise faults. `time_s` [T] must be
    strictly increasing and cover every query time; `values` is [T, 15] in `signals` order.

    Heading psi (row `signals.HEADING_ROW`, deg) is unwrapped over the whole record before
    interpolating (so a 359 -> 1 deg crossing between two samples does not interpolate through
    180 deg), then each window is shifted by a multiple of 360 deg so its oldest column lies in
    [0, 360): the row is continuous along the columns, as if unwrapped within the window.
    """
    time_s = np.asarray(time_s, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    t_end = np.asarray(t_end, dtype=np.float64)
    if values.ndim != 2 or values.shape != (len(time_s), signals.N_SIGNALS):
        raise ValueError(
            f"values must be [T={len(time_s)}, {signals.N_SIGNALS}], got {values.shape}"
        )
    if len(time_s) < 2 or np.any(np.diff(time_s) <= 0):
        raise ValueError("time_s must hold >= 2 strictly increasing samples")
    bad = ~np.isfinite(values).all(axis=0)
    if bad.any():
        raise ValueError(
            f"non-finite values in {[signals.COLUMNS[i] for i in np.flatnonzero(bad)]}"
        )

    query = column_times(t_end, window_s, n_columns)
    if query.size and (
        query.min() < time_s[0] - _TIME_TOL_S or query.max() > time_s[-1] + _TIME_TOL_S
    ):
        raise ValueError("windows reach outside the sampled time range")

    series = values.copy()
    series[:, signals.HEADING_ROW] = np.unwrap(series[:, signals.HEADING_ROW], period=360.0)
    flat = query.ravel()
    raw = np.empty((len(t_end), signals.N_SIGNALS, n_columns), dtype=np.float64)
    for i in range(signals.N_SIGNALS):
        raw[:, i, :] = np.interp(flat, time_s, series[:, i]).reshape(query.shape)

    psi = raw[:, signals.HEADING_ROW, :]
    psi -= 360.0 * np.floor(psi[:, :1] / 360.0)
    return raw


def normalise_rows(raw: np.ndarray) -> np.ndarray:
    """Per-row linear map (x - min) / (max - min) to [0, 1], float32 [N, 15, C].

    A constant row becomes all 0 (no division by zero, no NaN). A row whose spread is below
    1e-9 of its magnitude counts as constant too: such a spread is float rounding (e.g. from
    interpolation), and stretching it to [0, 1] would draw pure rounding noise.
    """
    raw = np.asarray(raw, dtype=np.float64)
    lo = raw.min(axis=-1, keepdims=True)
    hi = raw.max(axis=-1, keepdims=True)
    span = hi - lo
    flat = span <= _EXACT_TOL * np.maximum(np.abs(lo), np.abs(hi))
    safe = np.where(flat, 1.0, span)
    out = np.where(flat, 0.0, (raw - lo) / safe)
    return out.astype(np.float32)


def label_windows(
    t_end: np.ndarray,
    faults: pd.DataFrame,
    window_s: float = WINDOW_S,
    min_fault_s: float = 2.0,
    n_columns: int = N_COLUMNS,
) -> pd.DataFrame:
    """Label each window [t_end - window_s, t_end] from the fault table's intervals.

    A fault (active on start_s <= t < end_s) labels the window if it overlaps the span for at
    least `min_fault_s` s; if several do, the longest overlap wins (ties: the earlier row).
    Columns: `case` (0 if none), `fault_id` (-1), `fault_overlap_s` (s; 0), `fault_col_start`
    and `fault_col_end` (inclusive indices of the columns whose times lie in [start_s, end_s),
    -1 if none), `fully_covered` (the fault is a drift or loss and covers the whole span, so
    row normalisation makes the SDI look clean), `faulty_unlabelled` (labelled 0, yet some
    fault touches the span, so the window holds faulty samples too brief to label; drop these
    where clean windows must be clean).
    """
    t_end = np.asarray(t_end, dtype=np.float64)
    n = len(t_end)
    starts = faults["start_s"].to_numpy(dtype=np.float64)
    ends = faults["end_s"].to_numpy(dtype=np.float64)
    t0 = t_end - window_s

    # [N, F] overlap of every window with every fault; a flight has few faults (1 per minute)
    overlap = np.minimum(t_end[:, None], ends) - np.maximum(t0[:, None], starts)
    overlap = np.clip(overlap, 0.0, None)
    qualifies = overlap >= min_fault_s - 1e-9
    scored = np.where(qualifies, overlap, -1.0)
    best = scored.argmax(axis=1) if len(starts) else np.zeros(n, dtype=np.int64)
    hit = qualifies[np.arange(n), best] if len(starts) else np.zeros(n, dtype=bool)

    case = np.zeros(n, dtype=np.int64)
    fault_id = np.full(n, -1, dtype=np.int64)
    fault_overlap = np.zeros(n, dtype=np.float64)
    col_start = np.full(n, -1, dtype=np.int64)
    col_end = np.full(n, -1, dtype=np.int64)
    fully = np.zeros(n, dtype=bool)
    # a fault touches the span if any time in [t0, t_end] lies in [start_s, end_s)
    touched = ((starts <= t_end[:, None]) & (ends > t0[:, None])).any(axis=1)
    if hit.any():
        idx = best[hit]
        f_case = faults["case"].to_numpy(dtype=np.int64)[idx]
        f_start, f_end = starts[idx], ends[idx]
        case[hit] = f_case
        fault_id[hit] = faults["fault_id"].to_numpy(dtype=np.int64)[idx]
        fault_overlap[hit] = overlap[hit, idx]

        cols = column_times(t_end[hit], window_s, n_columns)
        inside = (cols >= f_start[:, None]) & (cols < f_end[:, None])
        any_in = inside.any(axis=1)
        first = inside.argmax(axis=1)
        last = n_columns - 1 - inside[:, ::-1].argmax(axis=1)
        col_start[hit] = np.where(any_in, first, -1)
        col_end[hit] = np.where(any_in, last, -1)

        # a constant offset over the whole window is removed by row normalisation
        offset_like = np.isin(f_case, [c for c, fc in FAULT_CASES.items() if fc.kind != "noise"])
        fully[hit] = offset_like & (f_start <= t0[hit]) & (f_end > t_end[hit])

    return pd.DataFrame(
        {
            "case": case,
            "fault_id": fault_id,
            "fault_overlap_s": fault_overlap,
            "fault_col_start": col_start,
            "fault_col_end": col_end,
            "fully_covered": fully,
            "faulty_unlabelled": touched & ~hit,
        }
    )


def _block_position(t: np.ndarray, segment_s: float) -> np.ndarray:
    """t / segment_s, snapped to the integer when within rounding of a block boundary."""
    q = np.asarray(t, dtype=np.float64) / segment_s
    r = np.round(q)
    return np.where(np.abs(q - r) <= _EXACT_TOL * np.maximum(1.0, np.abs(r)), r, q)


def segments(t_end: np.ndarray, window_s: float, segment_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Block of each window's start, and whether the window straddles two blocks.

    Blocks are [m * segment_s, (m + 1) * segment_s) counted from t = 0, the same origin as
    `faults.plan_faults`. segment = floor((t_end - window_s) / segment_s), int64. A window
    straddles if its end lies in a later block than its start; a window ending exactly on a
    boundary (within 1e-9 relative) does not straddle: its span (start, t_end] stays in the
    start's block. Returns (segment int64 [N], straddles bool [N]).
    """
    if not segment_s > 0:
        raise ValueError(f"segment_s must be > 0, got {segment_s}")
    t_end = np.asarray(t_end, dtype=np.float64)
    seg = np.floor(_block_position(t_end - window_s, segment_s)).astype(np.int64)
    end_block = np.ceil(_block_position(t_end, segment_s)).astype(np.int64) - 1
    return seg, end_block > seg


def stack_flight(
    flight_df: pd.DataFrame,
    faults_df: pd.DataFrame,
    *,
    aircraft: str,
    flight: str,
    window_s: float = WINDOW_S,
    stride_s: float,
    min_fault_s: float,
    segment_s: float,
) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    """All SDIs of one fault-injected flight: (sdi float32 [N, 15, 31], labels int64 [N], meta).

    Window ends run from the first sample time + window_s to the last sample time, every
    `stride_s` s. `flight_df` has `time_s` and `signals.COLUMNS`; `faults_df` is the plan of
    `faults.plan_faults` used to inject it. meta has `META_COLUMNS`; labels == meta.case.
    """
    t = flight_df[signals.TIME_COLUMN].to_numpy(dtype=np.float64)
    values = flight_df[list(signals.COLUMNS)].to_numpy(dtype=np.float64)
    t_end = window_ends(t[0], t[-1], window_s, stride_s) if len(t) else np.empty(0)

    if len(t_end):
        sdi = normalise_rows(sample_windows(t, values, t_end, window_s, N_COLUMNS))
    else:
        sdi = np.empty((0, signals.N_SIGNALS, N_COLUMNS), dtype=np.float32)
    labels = label_windows(t_end, faults_df, window_s, min_fault_s, N_COLUMNS)
    seg, straddles = segments(t_end, window_s, segment_s)

    meta = pd.DataFrame(
        {
            "aircraft": pd.Series([aircraft] * len(t_end), dtype=str),
            "flight": pd.Series([flight] * len(t_end), dtype=str),
            "segment": seg,
            "straddles": straddles,
            "t_end": t_end,
        }
    )
    meta = pd.concat([meta, labels], axis=1)[list(META_COLUMNS)]
    return sdi, meta["case"].to_numpy(dtype=np.int64), meta


def check_sdi(cfg: Config) -> None:
    """`sdi` and the flights against the fixed window; ConfigError naming the key."""
    sdi = cfg.sdi
    check(
        0 <= sdi.min_fault_s <= WINDOW_S,
        "sdi.min_fault_s",
        f"must lie in [0, {WINDOW_S:g}] s (the window), got {sdi.min_fault_s}",
    )
    check(
        sdi.segment_s >= WINDOW_S,
        "sdi.segment_s",
        f"must be >= the {WINDOW_S:g} s window, got {sdi.segment_s}",
    )
    for name, f in cfg.flights.items():
        seconds = f.duration_min * 60
        check(
            WINDOW_S <= seconds,
            f"flights.{name}.duration_min",
            f"flight {name} ({seconds:.0f} s) is shorter than the {WINDOW_S:g} s SDI window",
        )
