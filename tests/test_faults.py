"""Table 3 and fault injection (aerofdc.data.faults), on a synthetic smooth flight."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from aerofdc.data import signals
from aerofdc.data.faults import (
    CLASS_NAMES,
    FAULT_CASES,
    MAG_COLUMNS,
    N_CLASSES,
    PLAN_COLUMNS,
    inject,
    plan_faults,
)

RATE_HZ = 20.0
DURATION_S = 600.0


def synthetic_flight(duration_s: float = DURATION_S, rate_hz: float = RATE_HZ) -> pd.DataFrame:
    """Smooth made-up flight with all 15 measured columns plus one extra column."""
    t = np.arange(round(duration_s * rate_hz) + 1) / rate_hz
    w = 2 * np.pi / 97.0
    data = {
        "V_mps": 120 + 5 * np.sin(w * t),
        "alpha_deg": 3 + 0.5 * np.sin(1.3 * w * t),
        "beta_deg": 0.2 * np.sin(0.7 * w * t),
        "p_dps": 0.5 * np.sin(2 * w * t),
        "q_dps": 0.3 * np.cos(1.7 * w * t),
        "r_dps": 0.4 * np.sin(0.9 * w * t),
        "psi_deg": (30 + 0.8 * t) % 360.0,
        "theta_deg": 2 + 0.4 * np.sin(w * t),
        "phi_deg": 5 * np.sin(0.5 * w * t),
        "Gx_g": 0.02 * np.sin(w * t),
        "Gy_g": 0.01 * np.cos(w * t),
        "Gz_g": -1 + 0.05 * np.sin(1.1 * w * t),
        "x_m": 120 * t,
        "y_m": 300 * np.sin(0.2 * w * t),
        "z_m": -20 * np.sin(0.3 * w * t),
    }
    df = pd.DataFrame({signals.TIME_COLUMN: t} | {c: data[c] for c in signals.COLUMNS})
    df["true_V_mps"] = df["V_mps"]  # an extra column that must survive untouched
    return df


@pytest.fixture
def flight() -> pd.DataFrame:
    return synthetic_flight()


def one_fault(case: int, mags: tuple[float, ...], start: float = 100.0, end: float = 160.0):
    m = list(mags) + [np.nan] * (3 - len(mags))
    return pd.DataFrame([(0, case, start, end, *m)], columns=list(PLAN_COLUMNS))


# --- Table 3 -----------------------------------------------------------------------------

EXPECTED_TABLE = {  # case: (sensors, kind, low, high), transcribed from the paper's Table 3
    1: (("V",), "loss", 0.5, 1.0),
    2: (("alpha",), "drift", 5.0, 10.0),
    3: (("alpha",), "noise", 5.0, 10.0),
    4: (("beta",), "drift", 5.0, 10.0),
    5: (("beta",), "noise", 5.0, 10.0),
    6: (("p", "q", "r"), "drift", 5.0, 10.0),
    7: (("Gx", "Gy", "Gz"), "drift", 0.1, 0.3),
    8: (("p", "q", "r"), "noise", 5.0, 10.0),
    9: (("Gx", "Gy", "Gz"), "noise", 0.1, 0.3),
}


def test_fault_table_matches_paper_table_3():
    assert sorted(FAULT_CASES) == list(range(1, 10))
    for case, (sensors, kind, low, high) in EXPECTED_TABLE.items():
        fc = FAULT_CASES[case]
        assert (fc.case, fc.sensors, fc.kind, fc.low, fc.high) == (case, sensors, kind, low, high)
        assert set(fc.sensors) <= set(signals.NAMES)
    assert N_CLASSES == len(CLASS_NAMES) == 10
    assert CLASS_NAMES[0] == "no fault"
    assert len(set(CLASS_NAMES)) == 10


def test_fault_case_is_frozen():
    with pytest.raises(AttributeError):
        FAULT_CASES[2].low = 0.0  # type: ignore[misc]


# --- plan_faults -------------------------------------------------------------------------


def test_plan_faults_stay_inside_blocks_and_last_long_enough():
    plan = plan_faults(3600.0, 60.0, 5.0, np.random.default_rng(1))
    assert list(plan.columns) == list(PLAN_COLUMNS)
    assert len(plan) == 60
    assert plan["fault_id"].tolist() == list(range(60))
    assert plan["fault_id"].dtype == np.int64 and plan["case"].dtype == np.int64
    block = np.arange(60) * 60.0
    assert np.all(plan["start_s"] >= block)
    assert np.all(plan["end_s"] <= block + 60.0)
    assert np.all(plan["end_s"] - plan["start_s"] >= 5.0)
    # onsets really spread over the block, not all at its start
    assert (plan["start_s"] - block).std() > 5.0


def test_partial_last_block_gets_no_fault():
    assert len(plan_faults(659.0, 60.0, 5.0, np.random.default_rng(0))) == 10
    assert len(plan_faults(600.0, 60.0, 5.0, np.random.default_rng(0))) == 10
    empty = plan_faults(30.0, 60.0, 5.0, np.random.default_rng(0))
    assert len(empty) == 0 and list(empty.columns) == list(PLAN_COLUMNS)


def test_cases_appear_evenly_in_shuffled_cycles():
    for seed in range(5):
        nine = plan_faults(9 * 60.0, 60.0, 5.0, np.random.default_rng(seed))
        assert sorted(nine["case"]) == list(range(1, 10))
    cycles = plan_faults(27 * 60.0, 60.0, 5.0, np.random.default_rng(7))["case"]
    cycles = cycles.to_numpy().reshape(3, 9)
    for cycle in cycles:
        assert sorted(cycle) == list(range(1, 10))
    # reshuffled each cycle, not one order repeated (and not simply 1..9)
    assert len({tuple(c) for c in cycles}) > 1
    assert tuple(cycles[0]) != tuple(range(1, 10))


def test_same_seed_same_plan_other_seed_other_plan():
    a = plan_faults(1200.0, 60.0, 5.0, np.random.default_rng(42))
    b = plan_faults(1200.0, 60.0, 5.0, np.random.default_rng(42))
    c = plan_faults(1200.0, 60.0, 5.0, np.random.default_rng(43))
    pd.testing.assert_frame_equal(a, b)
    assert not np.allclose(a["start_s"], c["start_s"])


def test_magnitudes_in_table_range_with_both_signs():
    plan = plan_faults(9 * 60.0 * 40, 60.0, 5.0, np.random.default_rng(3))
    signs_seen: dict[int, set[float]] = {}
    for row in plan.itertuples(index=False):
        fc = FAULT_CASES[row.case]
        mags = np.array([getattr(row, m) for m in MAG_COLUMNS])
        n = len(fc.sensors)
        assert np.all(np.isnan(mags[n:]))
        size = np.abs(mags[:n])
        assert np.all((size >= fc.low) & (size <= fc.high))
        if fc.kind != "drift":
            assert np.all(mags[:n] > 0)
        else:
            signs_seen.setdefault(row.case, set()).update(np.sign(mags[:n]))
        if n == 3:  # each axis gets its own magnitude
            assert len(set(size)) == 3
    assert all(s == {-1.0, 1.0} for s in signs_seen.values())
    assert set(signs_seen) == {2, 4, 6, 7}


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"block_s": 5.0, "min_duration_s": 5.0}, "block_s"),
        ({"block_s": 60.0, "min_duration_s": 0.0}, "min_duration_s"),
        ({"block_s": 60.0, "min_duration_s": -1.0}, "min_duration_s"),
    ],
)
def test_plan_faults_validates_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        plan_faults(600.0, rng=np.random.default_rng(0), **kwargs)


# --- inject ------------------------------------------------------------------------------


def sensor_columns(case: int) -> list[str]:
    return [signals.COLUMNS[signals.row(n)] for n in FAULT_CASES[case].sensors]


CASE_MAGS = {
    1: (0.7,),
    2: (-7.5,),
    3: (6.0,),
    4: (8.0,),
    5: (9.0,),
    6: (5.5, -9.0, 7.0),
    7: (-0.15, 0.25, -0.3),
    8: (5.0, 7.5, 10.0),
    9: (0.1, 0.2, 0.3),
}


@pytest.mark.parametrize("case", sorted(FAULT_CASES))
def test_inject_changes_exactly_its_sensors_by_its_magnitude(flight, case):
    mags = CASE_MAGS[case]
    faulty = inject(flight, one_fault(case, mags), np.random.default_rng(5))
    t = flight["time_s"].to_numpy()
    inside = (t >= 100.0) & (t < 160.0)
    touched = sensor_columns(case)

    for col in flight.columns:
        before, after = flight[col].to_numpy(), faulty[col].to_numpy()
        if col in touched:
            # outside the interval the sensor is untouched, byte for byte
            assert before[~inside].tobytes() == after[~inside].tobytes()
        else:
            assert before.tobytes() == after.tobytes(), col

    fc = FAULT_CASES[case]
    for col, mag in zip(touched, mags, strict=True):
        before, after = flight[col].to_numpy()[inside], faulty[col].to_numpy()[inside]
        diff = after - before
        if fc.kind == "drift":
            np.testing.assert_allclose(diff, mag, rtol=0, atol=1e-9)
        elif fc.kind == "noise":
            assert diff.std() == pytest.approx(mag, rel=0.1)
            assert abs(diff.mean()) < 4 * mag / np.sqrt(inside.sum())
        else:
            np.testing.assert_allclose(after, (1 - mag) * before, rtol=1e-12)


def test_inject_labels_half_open_interval(flight):
    faulty = inject(flight, one_fault(2, (6.0,), start=100.0, end=130.0), np.random.default_rng(0))
    t = faulty["time_s"].to_numpy()
    assert faulty["case"].dtype == np.int64 and faulty["fault_id"].dtype == np.int64
    inside = (t >= 100.0) & (t < 130.0)
    assert np.all(faulty["case"].to_numpy()[inside] == 2)
    assert np.all(faulty["case"].to_numpy()[~inside] == 0)
    assert np.all(faulty["fault_id"].to_numpy()[~inside] == -1)
    at = {100.0: 6.0, 130.0: 0.0}  # start sample is faulty, end sample is not
    for time, offset in at.items():
        i = int(np.flatnonzero(t == time)[0])
        assert faulty["alpha_deg"].iat[i] - flight["alpha_deg"].iat[i] == pytest.approx(offset)


def test_inject_full_plan_labels_and_leaves_input_alone(flight):
    original = flight.copy()
    plan = plan_faults(600.0, 60.0, 5.0, np.random.default_rng(11))
    faulty = inject(flight, plan, np.random.default_rng(12))
    pd.testing.assert_frame_equal(flight, original)
    t = faulty["time_s"].to_numpy()
    expected_case = np.zeros(len(t), dtype=np.int64)
    expected_id = np.full(len(t), -1, dtype=np.int64)
    for f in plan.itertuples(index=False):
        m = (t >= f.start_s) & (t < f.end_s)
        expected_case[m], expected_id[m] = f.case, f.fault_id
    np.testing.assert_array_equal(faulty["case"], expected_case)
    np.testing.assert_array_equal(faulty["fault_id"], expected_id)
    # clean samples are untouched in every measured column
    clean = expected_case == 0
    for col in signals.COLUMNS:
        assert flight[col].to_numpy()[clean].tobytes() == faulty[col].to_numpy()[clean].tobytes()


def test_inject_noise_is_reproducible_from_rng(flight):
    plan = one_fault(8, (5.0, 6.0, 7.0))
    a = inject(flight, plan, np.random.default_rng(9))
    b = inject(flight, plan, np.random.default_rng(9))
    c = inject(flight, plan, np.random.default_rng(10))
    pd.testing.assert_frame_equal(a, b)
    assert not a["p_dps"].equals(c["p_dps"])


def test_inject_rejects_overlapping_faults_and_missing_columns(flight):
    two = pd.concat([one_fault(2, (6.0,), 100, 130), one_fault(4, (6.0,), 120, 150)])
    with pytest.raises(ValueError, match="overlap"):
        inject(flight, two, np.random.default_rng(0))
    with pytest.raises(ValueError, match="beta_deg"):
        inject(flight.drop(columns="beta_deg"), one_fault(2, (6.0,)), np.random.default_rng(0))
