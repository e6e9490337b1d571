"""SDI stacking (aerofdc.data.sdi) and the example figure, on synthetic flights."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from aerofdc.data import signals
from aerofdc.data.faults import PLAN_COLUMNS, inject, plan_faults
from aerofdc.data.sdi import (
    META_COLUMNS,
    column_times,
    label_windows,
    normalise_rows,
    sample_windows,
    segments,
    stack_flight,
    window_ends,
)
from aerofdc.report.sdi_figures import plot_sdi_examples

RATE_HZ = 20.0
PSI = signals.HEADING_ROW


def synthetic_flight(duration_s: float = 600.0, rate_hz: float = RATE_HZ) -> pd.DataFrame:
    """Smooth made-up flight at `rate_hz` with all 15 measured columns, starting at t = 0."""
    t = np.arange(round(duration_s * rate_hz) + 1) / rate_hz
    w = 2 * np.pi / 97.0
    rows = np.arange(signals.N_SIGNALS)[:, None]
    values = 10 + (rows + 1) * np.sin(w * (1 + 0.1 * rows) * t)  # every row varies, smoothly
    values[PSI] = (30 + 0.8 * t) % 360.0  # heading wraps 359 -> 0 a few times
    df = pd.DataFrame(values.T, columns=list(signals.COLUMNS))
    df.insert(0, signals.TIME_COLUMN, t)
    return df


def ramp_values(t: np.ndarray) -> np.ndarray:
    """[T, 15] linear ramps, a different slope per row (psi stays below 360)."""
    rows = np.arange(signals.N_SIGNALS)
    return 1.0 + 0.5 * t[:, None] * (rows + 1) / signals.N_SIGNALS


def fault_table(rows: list[tuple[int, int, float, float]]) -> pd.DataFrame:
    """(fault_id, case, start_s, end_s) rows; magnitudes do not matter for labelling."""
    return pd.DataFrame([(*r, 1.0, np.nan, np.nan) for r in rows], columns=list(PLAN_COLUMNS))


@pytest.fixture(scope="module")
def injected():
    flight = synthetic_flight()
    plan = plan_faults(600.0, 60.0, 5.0, np.random.default_rng(21))
    return inject(flight, plan, np.random.default_rng(22)), plan


# --- window_ends -------------------------------------------------------------------------


def test_window_ends_inclusive_and_drift_free():
    ends = window_ends(0.0, 600.0, 30.0, 0.1)
    assert ends.dtype == np.float64
    assert ends[0] == 30.0 and ends[-1] == pytest.approx(600.0)
    assert len(ends) == 5701
    np.testing.assert_array_equal(ends, 30.0 + np.arange(5701) * 0.1)
    assert len(window_ends(0.0, 29.9, 30.0, 1.0)) == 0
    np.testing.assert_array_equal(window_ends(5.0, 37.5, 30.0, 1.0), [35.0, 36.0, 37.0])


# --- sample_windows ----------------------------------------------------------------------


def test_linear_ramp_is_sampled_exactly_at_t_end_minus_k():
    t = np.arange(0, 200 * 20 + 1) / 20.0
    values = ramp_values(t)
    # ends on and between samples (20 Hz samples, ends offset by 0.013 s)
    t_end = np.array([30.0, 47.5, 100.013, 199.0])
    raw = sample_windows(t, values, t_end)
    assert raw.shape == (4, 15, 31) and raw.dtype == np.float64
    expected = ramp_values((t_end[:, None] - np.arange(30, -1, -1)).ravel())
    expected = expected.reshape(4, 31, 15).transpose(0, 2, 1)
    np.testing.assert_allclose(raw, expected, rtol=0, atol=1e-9)
    assert np.all(np.diff(raw, axis=2) > 0)  # column 0 oldest


def test_noise_spike_at_a_sample_time_survives_sampling():
    t = np.arange(0, 100 * 20 + 1) / 20.0
    values = np.ones((len(t), 15))
    i = int(np.flatnonzero(t == 60.0)[0])
    values[i, signals.row("alpha")] = 51.0  # one-sample spike: averaging would dilute it
    raw = sample_windows(t, values, np.array([70.0]))
    alpha = raw[0, signals.row("alpha")]
    assert alpha[20] == 51.0
    assert np.all(np.delete(alpha, 20) == 1.0)


def test_sample_windows_refuses_to_extrapolate():
    t = np.arange(0, 40 * 20 + 1) / 20.0
    with pytest.raises(ValueError, match="outside"):
        sample_windows(t, ramp_values(t), np.array([29.0]))
    with pytest.raises(ValueError, match="outside"):
        sample_windows(t, ramp_values(t), np.array([41.0]))


@pytest.mark.parametrize("offset", [0.0, 0.025, 0.98])  # 0.98: a column between 29.95 and 30 s
def test_heading_wrap_is_unwrapped_before_normalising(offset):
    t = np.arange(0, 100 * 20 + 1) / 20.0
    values = ramp_values(t)
    values[:, PSI] = (330.0 + 1.0 * t) % 360.0  # crosses 359 -> 0 at t = 30 s
    t_end = np.array([45.0, 50.0, 70.0]) + offset
    raw = sample_windows(t, values, t_end)
    psi = raw[:, PSI, :]
    np.testing.assert_allclose(np.diff(psi, axis=1), 1.0, atol=1e-9)
    assert np.all((psi[:, 0] >= 0) & (psi[:, 0] < 360))
    sdi = normalise_rows(raw)
    np.testing.assert_allclose(sdi[:, PSI, :], np.tile(np.arange(31) / 30, (3, 1)), atol=1e-6)


# --- normalise_rows ----------------------------------------------------------------------


def test_normalise_rows_range_dtype_and_constant_rows():
    rng = np.random.default_rng(0)
    raw = rng.normal(50, 20, size=(6, 15, 31))
    raw[:, 3, :] = 7.25  # constant row
    raw[:, 4, :] = 0.0  # constant zero row
    raw[:, 5, :] = 1e5 + np.arange(31) * 1e-12  # spread far below rounding of its magnitude
    sdi = normalise_rows(raw)
    assert sdi.dtype == np.float32 and sdi.shape == raw.shape
    assert not np.isnan(sdi).any()
    assert sdi.min() >= 0.0 and sdi.max() <= 1.0
    assert np.all(sdi[:, [3, 4, 5], :] == 0.0)
    varying = [r for r in range(15) if r not in (3, 4, 5)]
    assert np.all(sdi[:, varying].min(axis=2) == 0.0)
    assert np.all(sdi[:, varying].max(axis=2) == 1.0)
    # linear: an interior value keeps its relative position
    r = raw[0, 0]
    expected = (r - r.min()) / (r.max() - r.min())
    np.testing.assert_allclose(sdi[0, 0], expected, atol=1e-6)


# --- label_windows -----------------------------------------------------------------------


def test_label_needs_min_fault_s_of_overlap():
    faults = fault_table([(0, 3, 98.5, 140.0)])
    # window [70, 100] overlaps 1.5 s, [70.5, 100.5] 2.0 s, [71, 101] 2.5 s
    labels = label_windows(np.array([100.0, 100.5, 101.0]), faults, 30.0, 2.0)
    assert labels["case"].tolist() == [0, 3, 3]
    assert labels["fault_id"].tolist() == [-1, 0, 0]
    np.testing.assert_allclose(labels["fault_overlap_s"], [0.0, 2.0, 2.5])
    assert labels["faulty_unlabelled"].tolist() == [True, False, False]
    assert labels["case"].dtype == np.int64 and labels["fault_id"].dtype == np.int64


def test_label_two_faults_takes_the_longer_overlap():
    faults = fault_table([(0, 2, 50.0, 62.0), (1, 9, 65.0, 110.0)])
    # window [55, 85]: fault 0 overlaps 7 s, fault 1 20 s; [40, 70]: 12 s vs 5 s
    labels = label_windows(np.array([85.0, 70.0]), faults, 30.0, 2.0)
    assert labels["case"].tolist() == [9, 2]
    assert labels["fault_id"].tolist() == [1, 0]
    np.testing.assert_allclose(labels["fault_overlap_s"], [20.0, 12.0])


def test_fault_columns_match_the_interval():
    faults = fault_table([(0, 5, 104.5, 112.0)])
    labels = label_windows(np.array([120.0, 110.25]), faults, 30.0, 2.0)
    # window 1: columns at 90..120 s; 104.5 <= t < 112 -> 105..111 s -> columns 15..21
    # window 2: columns at 80.25..110.25 s; 105.25..110.25 s -> columns 25..30
    assert labels["fault_col_start"].tolist() == [15, 25]
    assert labels["fault_col_end"].tolist() == [21, 30]
    cols = column_times(np.array([120.0, 110.25]))
    for w in range(2):
        s, e = labels["fault_col_start"][w], labels["fault_col_end"][w]
        inside = (cols[w] >= 104.5) & (cols[w] < 112.0)
        np.testing.assert_array_equal(np.flatnonzero(inside), np.arange(s, e + 1))
    clean = label_windows(np.array([60.0]), faults, 30.0, 2.0)
    assert clean[["fault_col_start", "fault_col_end"]].iloc[0].tolist() == [-1, -1]


@pytest.mark.parametrize(
    ("case", "start", "end", "expected"),
    [
        (2, 60.0, 100.0, True),  # drift covering [65, 95]
        (1, 65.0, 95.1, True),  # loss from exactly the window start
        (7, 66.0, 100.0, False),  # drift missing the first second
        (2, 60.0, 95.0, False),  # drift over but ending at t_end: t_end sample is clean
        (3, 60.0, 100.0, False),  # noise covering the window stays visible
        (9, 60.0, 100.0, False),
    ],
)
def test_fully_covered_only_for_drift_or_loss_over_the_whole_span(case, start, end, expected):
    labels = label_windows(np.array([95.0]), fault_table([(0, case, start, end)]), 30.0, 2.0)
    assert labels["case"].iat[0] == case
    assert bool(labels["fully_covered"].iat[0]) is expected


def test_no_faults_labels_everything_clean():
    labels = label_windows(np.array([30.0, 31.0]), fault_table([]), 30.0, 2.0)
    assert labels["case"].tolist() == [0, 0]
    assert not labels["faulty_unlabelled"].any() and not labels["fully_covered"].any()


# --- segments ----------------------------------------------------------------------------


def test_segments_and_straddles_with_exact_boundaries():
    t_end = np.array([30.0, 59.5, 60.0, 60.5, 89.5, 90.0, 120.0, 125.0])
    seg, straddles = segments(t_end, 30.0, 60.0)
    assert seg.dtype == np.int64 and straddles.dtype == bool
    # starts: 0, 29.5, 30, 30.5, 59.5, 60, 90, 95
    assert seg.tolist() == [0, 0, 0, 0, 0, 1, 1, 1]
    # ending exactly on 60 s or 120 s does not straddle; 60.5, 89.5 and 125 do
    assert straddles.tolist() == [False, False, False, True, True, False, False, True]
    # rounding near a boundary snaps to it
    seg2, str2 = segments(np.array([0.1 + 0.2 + 59.7 + 30.0]), 30.0, 60.0)
    assert (seg2[0], str2[0]) == (1, False)


# --- stack_flight ------------------------------------------------------------------------


def test_stack_flight_shapes_ranges_and_meta(injected):
    flight, plan = injected
    sdi, labels, meta = stack_flight(
        flight,
        plan,
        aircraft="D",
        flight="f01",
        window_s=30.0,
        stride_s=0.5,
        min_fault_s=2.0,
        segment_s=60.0,
    )
    n = len(window_ends(0.0, 600.0, 30.0, 0.5))
    assert sdi.shape == (n, 15, 31) and sdi.dtype == np.float32
    assert sdi.min() >= 0.0 and sdi.max() <= 1.0 and not np.isnan(sdi).any()
    assert labels.dtype == np.int64
    assert list(meta.columns) == list(META_COLUMNS)
    np.testing.assert_array_equal(labels, meta["case"])
    assert meta["t_end"].iloc[0] == 30.0 and meta["t_end"].iloc[-1] == 600.0
    assert (meta["aircraft"] == "D").all() and (meta["flight"] == "f01").all()
    assert set(labels) == set(range(10))  # 10 blocks, all 9 cases, plus clean windows
    # psi wraps in this flight, yet its normalised row never jumps between columns
    assert np.abs(np.diff(sdi[:, PSI, :], axis=1)).max() < 0.1


def test_clean_windows_contain_no_faulty_sample(injected):
    flight, plan = injected
    _, labels, meta = stack_flight(
        flight,
        plan,
        aircraft="D",
        flight="f01",
        window_s=30.0,
        stride_s=0.5,
        min_fault_s=2.0,
        segment_s=60.0,
    )
    t = flight["time_s"].to_numpy()
    faulty = flight["case"].to_numpy() != 0
    # faulty samples per window [t_end - 30, t_end], by a cumulative count over the samples
    count = np.concatenate([[0], np.cumsum(faulty)])
    lo = np.searchsorted(t, meta["t_end"].to_numpy() - 30.0, side="left")
    hi = np.searchsorted(t, meta["t_end"].to_numpy(), side="right")
    n_faulty = count[hi] - count[lo]
    clean = (labels == 0) & ~meta["faulty_unlabelled"].to_numpy()
    assert clean.sum() > 100
    assert np.all(n_faulty[clean] == 0)
    # and every case-0 window that does hold faulty samples is flagged
    assert np.all(meta["faulty_unlabelled"].to_numpy() == ((labels == 0) & (n_faulty > 0)))
    # labelled windows hold their fault's samples
    assert np.all(n_faulty[labels > 0] > 0)


def test_stack_flight_shows_drift_as_a_step_in_its_row():
    flight = synthetic_flight(200.0)
    plan = pd.DataFrame([(0, 4, 100.0, 140.0, 8.0, np.nan, np.nan)], columns=list(PLAN_COLUMNS))
    faulty = inject(flight, plan, np.random.default_rng(0))
    sdi, labels, meta = stack_flight(
        faulty,
        plan,
        aircraft="D",
        flight="f",
        window_s=30.0,
        stride_s=1.0,
        min_fault_s=2.0,
        segment_s=60.0,
    )
    w = int(np.flatnonzero(meta["t_end"].to_numpy() == 115.0)[0])
    assert labels[w] == 4
    beta = sdi[w, signals.row("beta")]
    s, e = meta["fault_col_start"].iat[w], meta["fault_col_end"].iat[w]
    assert (s, e) == (15, 30)
    assert beta[s:].min() > beta[:s].max()  # the drift lifts exactly the faulty columns
    untouched = [r for r in range(15) if r != signals.row("beta")]
    clean_sdi, *_ = stack_flight(
        flight,
        plan.iloc[:0],
        aircraft="D",
        flight="f",
        window_s=30.0,
        stride_s=1.0,
        min_fault_s=2.0,
        segment_s=60.0,
    )
    np.testing.assert_array_equal(sdi[w, untouched], clean_sdi[w, untouched])


def test_stack_flight_shorter_than_a_window_is_empty():
    flight = synthetic_flight(20.0)
    sdi, labels, meta = stack_flight(
        flight,
        plan_faults(20.0, 60.0, 5.0, np.random.default_rng(0)),
        aircraft="D",
        flight="f",
        stride_s=1.0,
        min_fault_s=2.0,
        segment_s=60.0,
    )
    assert sdi.shape == (0, 15, 31) and labels.shape == (0,) and len(meta) == 0
    assert list(meta.columns) == list(META_COLUMNS)


# --- figure ------------------------------------------------------------------------------


def test_plot_sdi_examples_writes_png_atomically(injected, tmp_path):
    flight, plan = injected
    sdi, labels, meta = stack_flight(
        flight,
        plan,
        aircraft="D",
        flight="f01",
        window_s=30.0,
        stride_s=2.0,
        min_fault_s=2.0,
        segment_s=60.0,
    )
    keep = labels != 5  # one class missing -> an empty panel, no error
    out = plot_sdi_examples(
        sdi[keep], labels[keep], tmp_path / "fig4.png", meta=meta[keep].reset_index(drop=True)
    )
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["fig4.png"]
