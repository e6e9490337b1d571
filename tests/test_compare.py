"""The Table 4 comparison and the pick by validation accuracy."""

import pytest

from aerofdc.report.compare import comparison, markdown, pick


def summary(method, fold, test, val, f1=0.5, majority=0.25):
    return {
        "method": method,
        "fold": fold,
        "table4_test_acc": test,
        "val_acc": val,
        "test_f1": f1,
        "test_majority_rate": majority,
    }


def test_one_row_per_method_with_fold_columns_mean_and_std():
    table = comparison(
        [
            summary("all_tile", 0, 0.90, 0.80),
            summary("all_tile", 1, 0.80, 0.82),
            summary("all_repeat", 0, 0.95, 0.70),
            summary("all_repeat", 1, 0.97, 0.72),
        ]
    )
    assert list(table.method) == ["All_Tile", "All_Repeat"]
    row = table.iloc[0]
    assert row["fold 0"] == pytest.approx(90) and row["fold 1"] == pytest.approx(80)
    assert row["mean"] == pytest.approx(85) and row["std"] == pytest.approx(7.0711, abs=1e-3)


def test_pick_is_by_validation_never_by_test_accuracy():
    table = comparison(
        [
            summary("all_tile", 0, 0.60, 0.90),
            summary("all_tile", 1, 0.60, 0.90),
            summary("all_repeat", 0, 0.99, 0.80),
            summary("all_repeat", 1, 0.99, 0.80),
        ]
    )
    assert pick(table) == "all_tile"


def test_ties_in_validation_go_to_the_lower_std():
    table = comparison(
        [
            summary("all_tile", 0, 0.9, 0.70),
            summary("all_tile", 1, 0.9, 0.90),
            summary("all_flip", 0, 0.9, 0.80),
            summary("all_flip", 1, 0.9, 0.80),
        ]
    )
    assert pick(table) == "all_flip"


def test_markdown_marks_the_pick_and_notes_the_papers_discrepancy():
    table = comparison([summary("all_tile", 0, 0.9, 0.8), summary("all_repeat", 0, 0.8, 0.7)])
    text = markdown(table, "all_tile", "random", "header")
    assert "| All_Tile (picked) |" in text and "All_Repeat" in text and "97.37" in text
