"""Cross-validation folds: both splitters, their invariants, and determinism."""

import numpy as np
import pandas as pd
import pytest

from aerofdc.data.folds import make_folds, summary, windows


def fake_meta(
    n_flights: int = 4, windows_per_flight: int = 97, segment_every: int = 20
) -> pd.DataFrame:
    rows = []
    for f in range(n_flights):
        for i in range(windows_per_flight):
            rows.append(
                {
                    "flight": f"F{f}",
                    "segment": i // segment_every,
                    "straddles": i % segment_every == 0 and i > 0,
                }
            )
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def table():
    return make_folds(fake_meta(), n_folds=5, seed=3, val_fraction=0.15)


def test_every_window_is_tested_exactly_once_per_splitter(table):
    for splitter in ("random", "grouped"):
        tested = np.concatenate([windows(table, splitter, k, "test") for k in range(5)])
        dropped = windows(table, splitter, 0, "dropped")
        assert len(np.unique(tested)) == len(tested)
        assert len(tested) + len(dropped) == 4 * 97


def test_random_folds_are_equal_within_one(table):
    sizes = [len(windows(table, "random", k, "test")) for k in range(5)]
    assert max(sizes) - min(sizes) <= 1
    assert len(windows(table, "random", 0, "dropped")) == 0


def test_grouped_never_puts_a_segment_on_both_sides(table):
    meta = fake_meta()
    group = meta.flight + "/" + meta.segment.astype(str)
    for k in range(5):
        test = set(group[windows(table, "grouped", k, "test")])
        for role in ("train", "val"):
            assert not test & set(group[windows(table, "grouped", k, role)]), (k, role)
        val = set(group[windows(table, "grouped", k, "val")])
        assert not val & set(group[windows(table, "grouped", k, "train")]), k


def test_grouped_drops_exactly_the_straddling_windows(table):
    meta = fake_meta()
    assert set(windows(table, "grouped", 2, "dropped")) == set(np.flatnonzero(meta.straddles))


def test_validation_comes_from_the_training_part_never_the_test_part(table):
    for splitter in ("random", "grouped"):
        for k in range(5):
            val, test, train = (
                set(windows(table, splitter, k, r)) for r in ("val", "test", "train")
            )
            assert val and not val & test and not val & train
            assert 0.05 < len(val) / (len(val) + len(train)) < 0.3


def test_same_seed_same_folds_other_seed_other_folds(table):
    again = make_folds(fake_meta(), n_folds=5, seed=3, val_fraction=0.15)
    pd.testing.assert_frame_equal(table, again)
    other = make_folds(fake_meta(), n_folds=5, seed=4, val_fraction=0.15)
    assert not np.array_equal(
        windows(table, "random", 0, "test"), windows(other, "random", 0, "test")
    )


def test_too_few_segments_for_grouped_folds_names_the_key():
    with pytest.raises(ValueError, match="cv.n_folds"):
        make_folds(fake_meta(n_flights=1, windows_per_flight=30), n_folds=5)


def test_summary_counts_roles_and_majority_rate(table):
    labels = np.zeros(4 * 97, dtype=np.int64)
    labels[::4] = 3
    s = summary(table, labels)
    assert set(s.splitter) == {"random", "grouped"}
    assert (s.test_majority_rate > 0.6).all() and (s.test_majority_rate < 0.9).all()
    random_rows = s[s.splitter == "random"]
    assert (random_rows[["train", "val", "test"]].sum(axis=1) == 4 * 97).all()
