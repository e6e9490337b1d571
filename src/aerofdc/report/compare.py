"""The paper's Table 4: test accuracy per augmentation method and fold, mean and STD, and the
method picked for pruning by validation accuracy (never by test accuracy)."""

from __future__ import annotations

from typing import Any

import pandas as pd

from aerofdc.data.augment import METHODS

PAPER_NOTE = (
    "The paper's text names All_Repeat as the best method, while its Table 4 favours All_Tile, "
    "and its Table 5 'before' accuracy (97.37%) is LR_Flip_Repeat's mean. Nothing here assumes a "
    "winner: the pick is the highest mean validation accuracy over folds, then the lowest STD."
)


def comparison(summaries: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per method: Table 4 test accuracy [%] per fold, mean, STD (n - 1), and the
    validation accuracy, test macro-F1 and test majority-class rate used beside it."""
    df = pd.DataFrame(summaries)
    rows = []
    for method, part in df.groupby("method", sort=False):
        part = part.sort_values("fold")
        row: dict[str, Any] = {"method": METHODS[method], "key": method}
        for _, s in part.iterrows():
            row[f"fold {s.fold}"] = 100 * s.table4_test_acc
        acc = 100 * part.table4_test_acc
        row.update(
            {
                "mean": acc.mean(),
                "std": acc.std(ddof=1),
                "val_mean": 100 * part.val_acc.mean(),
                "val_std": 100 * part.val_acc.std(ddof=1),
                "test_macro_f1": part.test_f1.mean(),
                "majority_rate": 100 * part.test_majority_rate.mean(),
            }
        )
        rows.append(row)
    return pd.DataFrame(rows)


def pick(table: pd.DataFrame) -> str:
    """The method key with the highest mean validation accuracy, then the lowest STD of it."""
    ranked = table.assign(_std=table.val_std.fillna(0)).sort_values(
        ["val_mean", "_std"], ascending=[False, True], kind="stable"
    )
    return str(ranked.key.iloc[0])


def markdown(table: pd.DataFrame, picked: str, splitter: str, header: str) -> str:
    folds = [c for c in table.columns if c.startswith("fold ")]
    lines = [
        f"# Augmentation methods compared (cf. paper Table 4), {splitter} folds",
        "",
        header,
        "",
        (
            "Test accuracy [%] per fold is the mean of the fold's last min(5, epochs) epochs, as "
            "in the paper. "
            "Validation accuracy (from each fold's training part) picks the method; macro-F1 and "
            "the "
            "majority-class rate of the test parts stand beside it."
        ),
        "",
        "| Method | "
        + " | ".join(folds)
        + " | Mean | STD | Val mean | Test macro-F1 | Majority rate |",
        "|---" * (len(folds) + 6) + "|",
    ]
    for _, r in table.iterrows():
        mark = " (picked)" if r.key == picked else ""
        std = f"{r['std']:.2f}" if pd.notna(r["std"]) else "– (one fold)"
        cells = [f"{r[c]:.2f}" for c in folds] + [
            f"{r['mean']:.2f}",
            std,
            f"{r.val_mean:.2f}",
            f"{r.test_macro_f1:.3f}",
            f"{r.majority_rate:.2f}",
        ]
        lines.append(f"| {r.method}{mark} | " + " | ".join(cells) + " |")
    lines += ["", f"Picked for pruning: **{METHODS[picked]}** (`{picked}`).", "", PAPER_NOTE, ""]
    return "\n".join(lines)
