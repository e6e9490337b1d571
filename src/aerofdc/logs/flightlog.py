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
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import yaml

from aerofdc.data import signals
from aerofdc.data.sdi import WINDOW_S
from aerofdc.errors import InputError
from aerofdc.io import atomic_file, write_table

LOG_COLUMNS: tuple[str, ...] = (signals.TIME_COLUMN, *signals.COLUMNS)
MAX_GAP_S = 2.0
# rows a log is read in at once (as text cells, some 60 bytes each: about 20 MB at 16 columns),
# so that memory stays flat with the log's length; only read_log holds a whole log
CHUNK_ROWS = 20_000
PARQUET = (".parquet", ".pq")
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


def _header(path: Path) -> list[str]:
    """The file's column names; LogError on a file that is missing, of another type, unreadable,
    or whose CSV header repeats a name (pandas would rename the second one)."""
    if not path.is_file():
        raise LogError(f"{path}: flight log not found")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        try:
            with path.open(encoding="utf-8-sig", newline="") as f:
                header = [name.strip() for name in next(csv.reader(f), [])]
        except UnicodeDecodeError as err:  # a binary file
            raise LogError(f"{path}: cannot be read as csv: {err}") from None
        if not header:
            raise LogError(f"{path}: cannot be read as csv: No columns to parse from file")
        repeated = sorted({name for name in header if header.count(name) > 1})
        if repeated:
            raise LogError(f"{path}: the header names column {repeated[0]} more than once")
        return header
    if suffix in PARQUET:
        try:
            return list(pq.ParquetFile(path).schema_arrow.names)
        except (ValueError, OSError) as err:  # pyarrow's ArrowInvalid is a ValueError
            raise LogError(f"{path}: cannot be read as {suffix[1:]}: {_first_line(err)}") from None
    raise LogError(f"{path}: unknown file type {suffix!r}; a flight log is .csv or .parquet")


def _first_line(err: Exception) -> str:
    return str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__


def _tables(path: Path, columns: list[str], chunk_rows: int) -> Iterator[pd.DataFrame]:
    """`columns` of the log in consecutive tables of at most `chunk_rows` rows (CSV cells as
    text, so that a bad cell can be quoted as written), indexed by data row from 0."""
    suffix, start = path.suffix.lower(), 0
    try:
        if suffix == ".csv":
            tables: Iterable[pd.DataFrame] = pd.read_csv(
                path,
                dtype=str,
                keep_default_na=False,
                skipinitialspace=True,
                usecols=columns,
                chunksize=chunk_rows,
                encoding="utf-8-sig",
            )
        else:
            batches = pq.ParquetFile(path).iter_batches(batch_size=chunk_rows, columns=columns)
            tables = (batch.to_pandas() for batch in batches)
        for table in tables:
            yield table.set_axis(pd.RangeIndex(start, start + len(table)))
            start += len(table)
    except (ValueError, OSError, pd.errors.ParserError) as err:
        raise LogError(f"{path}: cannot be read as {suffix[1:]}: {_first_line(err)}") from None


def _numeric(path: Path, table: pd.DataFrame, column: str) -> np.ndarray:
    """The column as float64; LogError at the first cell that is not a number."""
    raw = table[column]
    values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=np.float64)
    text = raw.astype(str).str.strip().str.lower()
    is_nan_text = text.isin(["nan", "inf", "-inf", "+inf", "infinity", "-infinity"]).to_numpy()
    bad = np.flatnonzero(np.isnan(values) & ~is_nan_text)
    if len(bad):
        r = int(table.index[bad[0]])
        raise LogError(f"{path}: column {column}, row {r + 1}: not a number: {raw.iloc[bad[0]]!r}")
    return values


def _measured(path: Path, table: pd.DataFrame, column: str, factor: float) -> np.ndarray:
    """The column in the log format's unit; LogError at the first cell that is not a number,
    NaN or inf."""
    values = _numeric(path, table, column)
    bad = np.flatnonzero(~np.isfinite(values))
    if len(bad):
        r = int(table.index[bad[0]])
        raise LogError(
            f"{path}: column {column}, row {r + 1}: {values[bad[0]]} (NaN or inf) is not a "
            "measurement"
        )
    return values * factor


@dataclass(frozen=True)
class LogFile:
    """A flight log on disk that passed every check (`open_log`), read again piece by piece
    (`pieces`), so that memory does not grow with the log's length."""

    path: Path
    sources: dict[str, str]  # log-format column -> the file's column
    factors: dict[str, float]  # log-format column -> unit factor (sign included)
    gaps: list[tuple[float, float]]  # (start, end) of every gap longer than the allowed one
    rows: int
    chunk_rows: int = CHUNK_ROWS

    def samples(self) -> Iterator[tuple[pd.Index, np.ndarray, np.ndarray]]:
        """(data rows, time_s [T], values [T, 15] in signals order and units) of consecutive
        pieces of at most chunk_rows rows, every cell checked."""
        columns = list(dict.fromkeys(self.sources.values()))
        for table in _tables(self.path, columns, self.chunk_rows):
            if table.empty:  # a header only
                continue
            t, *values = (
                _measured(self.path, table, self.sources[c], self.factors[c]) for c in LOG_COLUMNS
            )
            yield table.index, t, np.column_stack(values)

    def pieces(self) -> Iterator[FlightLog]:
        """The log as consecutive FlightLog pieces, each with the gaps that end in it."""
        for _, t, values in self.samples():
            gaps = [g for g in self.gaps if t[0] <= g[1] <= t[-1]]
            yield FlightLog(self.path, t, values, gaps)

    def read(self) -> FlightLog:
        """The whole log in memory."""
        pieces = list(self.pieces())
        return FlightLog(
            self.path,
            np.concatenate([p.time_s for p in pieces]),
            np.concatenate([p.values for p in pieces]),
            list(self.gaps),
        )


def open_log(
    path: str | Path,
    map_path: str | Path | None = None,
    *,
    max_gap_s: float = MAX_GAP_S,
    allow_gaps: bool = False,
    window_s: float = WINDOW_S,
    chunk_rows: int = CHUNK_ROWS,
) -> LogFile:
    """Check a flight log through, a piece of `chunk_rows` rows at a time, before any work is
    done on it. With `allow_gaps`, gaps longer than `max_gap_s` are returned (windows containing
    one are to be skipped) instead of raising."""
    path = Path(path)
    mapping = read_map(Path(map_path)) if map_path is not None else {}
    header = _header(path)
    sources = {c: mapping[c].source if c in mapping else c for c in LOG_COLUMNS}
    missing = [c for c, s in sources.items() if s not in header]
    if missing:
        c = missing[0]
        where = f" (mapped from {sources[c]!r})" if c in mapping else ""
        raise LogError(
            f"{path}: column {sources[c]}{where} missing{_suggest(sources[c], header)}; "
            f"{len(missing)} of the {len(LOG_COLUMNS)} required columns missing: "
            f"{', '.join(missing)}"
        )
    factors = {c: mapping[c].factor if c in mapping else 1.0 for c in LOG_COLUMNS}
    file = LogFile(path, sources, factors, [], 0, chunk_rows)
    time_name = sources[signals.TIME_COLUMN]
    first: float | None = None
    last: float | None = None
    rows = 0
    long: list[tuple[int, float, float]] = []  # (row of the later sample, step, time before it)
    for index, t, _ in file.samples():
        steps = np.diff(t if last is None else np.concatenate([[last], t]))
        before = t[:-1] if last is None else np.concatenate([[last], t[:-1]])
        row0 = int(index[0]) + (0 if last is None else -1)  # data row of steps' first sample
        if len(steps) and (steps <= 0).any():
            i = int(np.flatnonzero(steps <= 0)[0])
            r = row0 + i + 1  # 0-based row of the sample that does not increase
            raise LogError(
                f"{path}: column {time_name}, row {r + 1}: time {before[i] + steps[i]:g} s does "
                f"not increase (row {r}: {before[i]:g} s)"
            )
        long += [
            (row0 + int(i) + 1, float(steps[i]), float(before[i]))
            for i in np.flatnonzero(steps > max_gap_s)
        ]
        first = float(t[0]) if first is None else first
        last, rows = float(t[-1]), rows + len(t)
    duration = last - first if first is not None and last is not None else 0.0
    if duration < window_s:
        raise LogError(
            f"{path}: column {time_name}: the log spans {duration:g} s over {rows} rows, "
            f"shorter than one {window_s:g} s window"
        )
    rate = (rows - 1) / duration
    if rate < 1.0:
        raise LogError(f"{path}: column {time_name}: mean sample rate {rate:.3g} Hz is under 1 Hz")
    if long and not allow_gaps:
        r, step, before_gap = long[0]
        raise LogError(
            f"{path}: column {time_name}, row {r + 1}: a {step:g} s gap after {before_gap:g} s "
            f"is longer than max_gap_s = {max_gap_s:g} s (--allow-gaps skips the windows with gaps)"
        )
    gaps = [(float(b), float(b + step)) for _, step, b in long]
    return LogFile(path, sources, factors, gaps, rows, chunk_rows)


def read_log(
    path: str | Path,
    map_path: str | Path | None = None,
    *,
    max_gap_s: float = MAX_GAP_S,
    allow_gaps: bool = False,
    window_s: float = WINDOW_S,
) -> FlightLog:
    """Read and check a flight log whole (open_log, then every piece in memory); values come
    back in the log format's units and signal order."""
    opened = open_log(path, map_path, max_gap_s=max_gap_s, allow_gaps=allow_gaps, window_s=window_s)
    return opened.read()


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
