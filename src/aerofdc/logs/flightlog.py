"""Flight logs: the documented file format, a YAML map from other names and units, and checks.

A flight log is CSV or Parquet, one row per sample, with a header: `time_s` (strictly
increasing, any constant or varying rate of at least 1 Hz on average) and the 15 columns of
`aerofdc.data.signals.COLUMNS` in that module's units and sign conventions. Extra columns are
ignored. A map (YAML) renames a user's columns into these and converts their units:

    columns:
      time_s: {from: t, unit: ms}
      V_mps: {from: TAS, unit: kt}
      alpha_deg: {from: AOA, unit: rad}
      Gz_g: {from: acc_z, unit: m/s2, sign: -1}   # an up-positive accelerometer
      x_m: north_ft                               # a bare name: rename only

Every problem raises LogError with one message naming the file, the column and the row (the
1-based data row; the header is line 1, so data row r is line r + 1 of a CSV).
"""

from __future__ import annotations

import csv
import difflib
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from aerofdc.data import signals
from aerofdc.data.sdi import WINDOW_S
from aerofdc.errors import InputError
from aerofdc.io import atomic_file, write_table

LOG_COLUMNS: tuple[str, ...] = (signals.TIME_COLUMN, *signals.COLUMNS)
MAX_GAP_S = 2.0
G0 = 9.80665  # m/s^2 per g
# factor from a source unit to the log format's unit, keyed by the format's unit
UNITS: dict[str, dict[str, float]] = {
    "s": {"s": 1.0, "ms": 1e-3},
    "m/s": {"m/s": 1.0, "ft/s": 0.3048, "kt": 1852.0 / 3600.0, "km/h": 1.0 / 3.6},
    "deg": {"deg": 1.0, "rad": 180.0 / math.pi},
    "deg/s": {"deg/s": 1.0, "rad/s": 180.0 / math.pi},
    "g": {"g": 1.0, "m/s2": 1.0 / G0, "ft/s2": 0.3048 / G0},
    "m": {"m": 1.0, "ft": 0.3048, "km": 1000.0},
}
UNIT_OF = {signals.TIME_COLUMN: "s", **{s.column: s.unit for s in signals.SIGNALS}}


class LogError(InputError):
    """A flight log or its map that cannot be read as documented; the message says where."""


@dataclass(frozen=True)
class Mapping:
    source: str  # the user's column
    factor: float  # times the user's value gives the log format's unit (sign included)


@dataclass
class FlightLog:
    path: Path
    time_s: np.ndarray  # [T], strictly increasing
    values: np.ndarray  # [T, 15] in signals order and units
    gaps: list[tuple[float, float]]  # (start, end) of every gap longer than the allowed one


def read_map(path: Path) -> dict[str, Mapping]:
    """The column map of a YAML file; LogError names the file and the entry that is wrong."""
    if not path.is_file():
        raise LogError(f"{path}: map file not found")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise LogError(f"{path}: not valid YAML: {str(err).splitlines()[0]}") from None
    columns = raw.get("columns") if isinstance(raw, dict) else None
    if not isinstance(columns, dict):
        raise LogError(f"{path}: needs a `columns:` mapping of log-format columns to your columns")
    out = {}
    for target, spec in columns.items():
        if target not in UNIT_OF:
            raise LogError(
                f"{path}: columns.{target}: not a log-format column{_suggest(str(target), UNIT_OF)}"
            )
        spec = {"from": spec} if isinstance(spec, str) else spec
        if not isinstance(spec, dict) or not isinstance(spec.get("from"), str):
            raise LogError(
                f"{path}: columns.{target}: give a column name or {{from: NAME, unit: U, sign: -1}}"
            )
        unknown = set(spec) - {"from", "unit", "sign"}
        if unknown:
            raise LogError(
                f"{path}: columns.{target}: unknown keys {sorted(unknown)}; known: from, unit, sign"
            )
        units = UNITS[UNIT_OF[target]]
        unit = spec.get("unit", UNIT_OF[target])
        if unit not in units:
            raise LogError(
                f"{path}: columns.{target}: unknown unit {unit!r} for a {UNIT_OF[target]} column; "
                f"known: {', '.join(units)}"
            )
        sign = spec.get("sign", 1)
        if sign not in (1, -1):
            raise LogError(f"{path}: columns.{target}: sign must be 1 or -1, got {sign!r}")
        out[target] = Mapping(spec["from"], units[unit] * sign)
    return out


def _suggest(name: str, known: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _read_table(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise LogError(f"{path}: flight log not found")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        _check_header(path)
    try:
        if suffix == ".csv":
            return pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
        if suffix in (".parquet", ".pq"):
            return pd.read_parquet(path)
    except (ValueError, OSError, pd.errors.ParserError) as err:
        raise LogError(
            f"{path}: cannot be read as {suffix[1:]}: {str(err).splitlines()[0]}"
        ) from None
    raise LogError(f"{path}: unknown file type {suffix!r}; a flight log is .csv or .parquet")


def _check_header(path: Path) -> None:
    """LogError on a column name the CSV header repeats (pandas would rename the second one)."""
    try:
        with path.open(encoding="utf-8-sig", newline="") as f:
            header = [name.strip() for name in next(csv.reader(f), [])]
    except UnicodeDecodeError as err:  # a binary file
        raise LogError(f"{path}: cannot be read as csv: {err}") from None
    repeated = sorted({name for name in header if header.count(name) > 1})
    if repeated:
        raise LogError(f"{path}: the header names column {repeated[0]} more than once")


def _numeric(path: Path, table: pd.DataFrame, column: str) -> np.ndarray:
    """The column as float64; LogError at the first cell that is not a number."""
    raw = table[column]
    values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=np.float64)
    text = raw.astype(str).str.strip().str.lower()
    is_nan_text = text.isin(["nan", "inf", "-inf", "+inf", "infinity", "-infinity"]).to_numpy()
    bad = np.flatnonzero(np.isnan(values) & ~is_nan_text)
    if len(bad):
        r = int(bad[0])
        raise LogError(f"{path}: column {column}, row {r + 1}: not a number: {raw.iloc[r]!r}")
    return values


def read_log(
    path: str | Path,
    map_path: str | Path | None = None,
    *,
    max_gap_s: float = MAX_GAP_S,
    allow_gaps: bool = False,
    window_s: float = WINDOW_S,
) -> FlightLog:
    """Read and check a flight log; values come back in the log format's units and signal order.

    With `allow_gaps`, gaps longer than `max_gap_s` are returned (windows containing one are
    to be skipped) instead of raising.
    """
    path = Path(path)
    mapping = read_map(Path(map_path)) if map_path is not None else {}
    table = _read_table(path)
    sources = {c: mapping[c].source if c in mapping else c for c in LOG_COLUMNS}
    missing = [c for c, s in sources.items() if s not in table.columns]
    if missing:
        c = missing[0]
        where = f" (mapped from {sources[c]!r})" if c in mapping else ""
        raise LogError(
            f"{path}: column {sources[c]}{where} missing{_suggest(sources[c], table.columns)}; "
            f"{len(missing)} of the {len(LOG_COLUMNS)} required columns missing: "
            f"{', '.join(missing)}"
        )
    columns = {}
    for c in LOG_COLUMNS:
        values = _numeric(path, table, sources[c])
        bad = np.flatnonzero(~np.isfinite(values))
        if len(bad):
            r = int(bad[0])
            raise LogError(
                f"{path}: column {sources[c]}, row {r + 1}: {values[r]} (NaN or inf) is not a "
                "measurement"
            )
        columns[c] = values * (mapping[c].factor if c in mapping else 1.0)
    t = columns[signals.TIME_COLUMN]
    time_name = sources[signals.TIME_COLUMN]
    steps = np.diff(t)
    if len(steps) and (steps <= 0).any():
        r = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise LogError(
            f"{path}: column {time_name}, row {r + 1}: time {t[r]:g} s does not increase "
            f"(row {r}: {t[r - 1]:g} s)"
        )
    duration = float(t[-1] - t[0]) if len(t) else 0.0
    if duration < window_s:
        raise LogError(
            f"{path}: column {time_name}: the log spans {duration:g} s over {len(t)} rows, "
            f"shorter than one {window_s:g} s window"
        )
    rate = (len(t) - 1) / duration
    if rate < 1.0:
        raise LogError(f"{path}: column {time_name}: mean sample rate {rate:.3g} Hz is under 1 Hz")
    long = np.flatnonzero(steps > max_gap_s)
    if len(long) and not allow_gaps:
        r = int(long[0]) + 1
        raise LogError(
            f"{path}: column {time_name}, row {r + 1}: a {steps[r - 1]:g} s gap after "
            f"{t[r - 1]:g} s "
            f"is longer than max_gap_s = {max_gap_s:g} s (--allow-gaps skips the windows with gaps)"
        )
    values = np.column_stack([columns[c] for c in signals.COLUMNS])
    return FlightLog(path, t, values, [(float(t[i]), float(t[i + 1])) for i in long])


def write_log(table: pd.DataFrame, path: str | Path) -> Path:
    """Write the log-format columns of `table` as CSV or Parquet (by suffix), atomically."""
    path = Path(path)
    out = table[list(LOG_COLUMNS)]
    with atomic_file(path) as tmp:
        if path.suffix.lower() == ".csv":
            out.to_csv(tmp, index=False, float_format="%.9g")
        else:
            write_table(out, tmp)
    return path
