"""Table 3 of the paper (the 9 sensor fault cases) and their injection into a flight.

This module is the only place the fault table lives. Faults are additive, as in the paper:
a drift adds a constant bias, an extra-noise fault adds zero-mean Gaussian noise, and the
airspeed loss (case 1) removes a fraction k of the measured airspeed (V_faulty = (1-k) V).

Injection follows the paper: every whole block of 60 s of the flight holds one fault at a
random onset with a random duration, both inside the block. Units are those of
`aerofdc.data.signals` (deg, deg/s, g); the loss fraction k is dimensionless.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pandas as pd

from aerofdc.data import signals

FaultKind = Literal["drift", "noise", "loss"]

BLOCK_S = 60.0  # the paper's injection block: one fault in every 60 s of data
MAX_SENSORS = 3  # the most sensors one case touches (gyro and accel triads)
MAG_COLUMNS = tuple(f"mag_{i + 1}" for i in range(MAX_SENSORS))
FAULT_COLUMNS = ("fault_id", "case", "start_s", "end_s")  # a fault table: which, what, when
PLAN_COLUMNS = (*FAULT_COLUMNS, *MAG_COLUMNS)
NO_FAULTS = pd.DataFrame(columns=list(FAULT_COLUMNS))  # the fault table of a fault-free flight


@dataclass(frozen=True)
class FaultCase:
    """One row of Table 3.

    `low`..`high` is the magnitude range in the sensors' units (`signals`): a drift's absolute
    bias (sign drawn at random), a noise fault's standard deviation, or for the loss case the
    lost fraction k of airspeed.
    """

    case: int
    sensors: tuple[str, ...]  # paper names from signals.NAMES, in the order of mag_1..mag_3
    kind: FaultKind
    low: float
    high: float
    description: str


_GYRO = ("p", "q", "r")
_ACCEL = ("Gx", "Gy", "Gz")

FAULT_CASES: dict[int, FaultCase] = {
    c.case: c
    for c in (
        FaultCase(1, ("V",), "loss", 0.5, 1.0, "airspeed loss -(50%..100%)"),
        FaultCase(2, ("alpha",), "drift", 5.0, 10.0, "AOA drift +-(5..10) deg"),
        FaultCase(3, ("alpha",), "noise", 5.0, 10.0, "AOA extra noise 5..10 deg"),
        FaultCase(4, ("beta",), "drift", 5.0, 10.0, "sideslip drift +-(5..10) deg"),
        FaultCase(5, ("beta",), "noise", 5.0, 10.0, "sideslip extra noise 5..10 deg"),
        FaultCase(6, _GYRO, "drift", 5.0, 10.0, "gyro p,q,r drift +-(5..10) deg/s"),
        FaultCase(7, _ACCEL, "drift", 0.1, 0.3, "accel Gx,Gy,Gz drift +-(0.1..0.3) g"),
        FaultCase(8, _GYRO, "noise", 5.0, 10.0, "gyro p,q,r extra noise 5..10 deg/s"),
        FaultCase(9, _ACCEL, "noise", 0.1, 0.3, "accel Gx,Gy,Gz extra noise 0.1..0.3 g"),
    )
}

CLASS_NAMES: tuple[str, ...] = (
    "no fault",
    "V loss",
    "alpha drift",
    "alpha noise",
    "beta drift",
    "beta noise",
    "gyro drift",
    "accel drift",
    "gyro noise",
    "accel noise",
)
N_CLASSES = len(CLASS_NAMES)


def majority_rate(labels: np.ndarray) -> float:
    """The accuracy of always answering the most frequent class (NaN for no labels): the
    floor every accuracy is read against."""
    labels = np.asarray(labels, dtype=np.int64)
    return (
        float(np.bincount(labels, minlength=N_CLASSES).max() / len(labels))
        if len(labels)
        else float("nan")
    )


assert N_CLASSES == 1 + len(FAULT_CASES) == 10


def _case_sequence(n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` cases from a shuffled cycle of 1..9, reshuffled each cycle, so classes stay even."""
    cases = np.array(sorted(FAULT_CASES), dtype=np.int64)
    n_cycles = -(-n // len(cases))
    cycles = [rng.permutation(cases) for _ in range(n_cycles)]
    return np.concatenate(cycles)[:n] if cycles else np.empty(0, dtype=np.int64)


def _draw_magnitudes(fc: FaultCase, rng: np.random.Generator) -> np.ndarray:
    """Signed magnitude per sensor of the case, padded with NaN to MAX_SENSORS."""
    mags = np.full(MAX_SENSORS, np.nan)
    n = len(fc.sensors)
    size = rng.uniform(fc.low, fc.high, size=n)
    if fc.kind == "drift":
        # each axis drifts on its own: own size and own sign
        size = size * rng.choice((-1.0, 1.0), size=n)
    mags[:n] = size
    return mags


def plan_faults(
    duration_s: float, block_s: float, min_duration_s: float, rng: np.random.Generator
) -> pd.DataFrame:
    """One random fault in every whole block of `block_s` seconds from t = 0 (paper: 60 s).

    Onset is uniform in [block_start, block_end - min_duration_s]; the end is uniform in
    [onset + min_duration_s, block_end], so the fault lasts at least `min_duration_s` and
    stays inside its block. A partial block at the end of the flight gets no fault.

    Returns one row per fault with columns `PLAN_COLUMNS`: `fault_id` (0..), `case` (1..9),
    `start_s`, `end_s` (s; the fault is active on start_s <= t < end_s) and `mag_1..mag_3`
    (signed value per sensor of the case in its sensor order, sensor units; NaN where the case
    has fewer sensors; for the loss case mag_1 is the lost fraction k).
    """
    if not np.isfinite(duration_s) or duration_s < 0:
        raise ValueError(f"duration_s must be finite and >= 0, got {duration_s}")
    if not min_duration_s > 0:
        raise ValueError(f"min_duration_s must be > 0, got {min_duration_s}")
    if not block_s > min_duration_s:
        raise ValueError(f"block_s must be > min_duration_s ({min_duration_s}), got {block_s}")

    # tolerance so that e.g. 600.0 s / 60.0 s counts as 10 whole blocks despite rounding
    n_blocks = int(np.floor(duration_s / block_s + 1e-9))
    cases = _case_sequence(n_blocks, rng)
    rows = []
    for i, case in enumerate(cases):
        b0, b1 = i * block_s, (i + 1) * block_s
        start = rng.uniform(b0, b1 - min_duration_s)
        end = rng.uniform(start + min_duration_s, b1)
        rows.append((i, int(case), start, end, *_draw_magnitudes(FAULT_CASES[int(case)], rng)))
    dtypes: dict[str, type[np.generic]] = {"fault_id": np.int64, "case": np.int64}
    dtypes |= dict.fromkeys(("start_s", "end_s", *MAG_COLUMNS), np.float64)
    return pd.DataFrame(rows, columns=list(PLAN_COLUMNS)).astype(dtypes)


def _check_no_overlap(faults: pd.DataFrame) -> None:
    # overlapping faults would make the per-sample label ambiguous
    order = faults.sort_values("start_s")
    starts, ends = order["start_s"].to_numpy(), order["end_s"].to_numpy()
    if np.any(ends < starts):
        raise ValueError("faults: end_s before start_s")
    if np.any(starts[1:] < ends[:-1]):
        raise ValueError("faults: fault intervals overlap")


def inject(flight: pd.DataFrame, faults: pd.DataFrame, rng: np.random.Generator) -> pd.DataFrame:
    """Add the planned `faults` to a copy of the measured `flight`.

    `flight` needs `time_s` (s) and the measured columns `signals.COLUMNS`; other columns are
    kept untouched. A fault acts on samples with start_s <= time_s < end_s and changes only its
    case's sensors: drift adds mag, noise adds N(0, mag^2) drawn per sample from `rng`, loss
    multiplies V by (1 - k). Adds int64 columns `case` (0 where clean) and `fault_id`
    (-1 where clean).
    """
    missing = [c for c in (signals.TIME_COLUMN, *signals.COLUMNS) if c not in flight.columns]
    if missing:
        raise ValueError(f"flight lacks columns {missing}")
    _check_no_overlap(faults)

    out = flight.copy()
    t = out[signals.TIME_COLUMN].to_numpy(dtype=np.float64)
    case_col = np.zeros(len(out), dtype=np.int64)
    id_col = np.full(len(out), -1, dtype=np.int64)
    # work on float arrays and write each touched column back once
    touched: dict[str, np.ndarray] = {}

    for f in faults.itertuples(index=False):
        fc = FAULT_CASES[int(f.case)]
        mask = (t >= f.start_s) & (t < f.end_s)
        n = int(mask.sum())
        if n == 0:
            continue
        case_col[mask] = fc.case
        id_col[mask] = int(f.fault_id)
        for j, name in enumerate(fc.sensors):
            col = signals.COLUMNS[signals.row(name)]
            if col not in touched:
                touched[col] = out[col].to_numpy(dtype=np.float64, copy=True)
            x = touched[col]
            mag = float(getattr(f, MAG_COLUMNS[j]))
            if fc.kind == "drift":
                x[mask] += mag
            elif fc.kind == "noise":
                x[mask] += rng.normal(0.0, mag, size=n)
            else:  # loss: additive -k V, i.e. a Pitot tube losing a fraction k of its reading
                x[mask] *= 1.0 - mag

    for col, x in touched.items():
        out[col] = x
    out["case"] = case_col
    out["fault_id"] = id_col
    return out


def plan_and_inject(
    clean: pd.DataFrame, block_s: float, min_duration_s: float, rng: np.random.Generator
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(faulty flight, fault plan): one fault per whole block of a measured flight, injected."""
    plan = plan_faults(float(clean[signals.TIME_COLUMN].iloc[-1]), block_s, min_duration_s, rng)
    return inject(clean, plan, rng), plan
