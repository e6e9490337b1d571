"""The smoke pipeline's nets against the majority class of their test parts, and each pruned,
re-trained net against its parent.

Measured (smoke profile, this machine, 2026-12-18; `evaluated`: prune at a fixed ratio 0.5):
fine-tuned test accuracy 0.628 / 0.766 (All_Repeat) and 0.404 / 0.691 (All_Tile) on folds 0 /
1, against majority-class rates of 0.213 / 0.287; pruned and re-trained (10 epochs at prune.lr
1e-3), 0.298-0.383 on fold 0 and 0.372-0.521 on fold 1, 0.47-0.68 of their parent's accuracy.
On another machine (2026-12-21) the same data trained parents of 0.564 / 0.862, and 1e-3 left
l1 and l2 on fold 0 at the majority rate (0.213, 0.223: both checks failed); at 3e-3 (the
profile's since) 0.319-0.511 on fold 0 and 0.415-0.628 on fold 1, >= 0.48 of the parent. The
previous smoke profile (1/16 width, 3 epochs, a 5 s stride) answered "no fault" for every
window: 0.205 / 0.211 against 0.282 / 0.211, pruned nets the same, and these checks fail on it
(the note of issue 21 has the output).
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
from conftest import majority_rate_of

MARGIN = 0.05  # above the majority-class rate: 5 of fold 0's 94 test windows; measured >= 0.085
SHARE = 0.4  # of the parent's test accuracy a pruned net keeps; measured >= 0.47


def nets_of(work: Path) -> list[tuple[str, int, float]]:
    """(net, fold, test accuracy) of every fine-tuned and every pruned net of the run."""
    nets = []
    for path in sorted((work / "models" / "finetune").glob("*/fold*/summary.json")):
        s = json.loads(path.read_text())
        nets.append((f"fine-tuned {s['method']}", s["fold"], s["test_acc"]))
    folds = pd.read_csv(work / "reports" / "pruning_folds.csv")
    for r in folds[folds.stage == "after"].itertuples():
        nets.append((f"{r.criterion}-pruned", r.fold, r.accuracy))
    return nets


def test_every_smoke_net_beats_its_test_parts_majority_class(evaluated):
    nets = nets_of(evaluated)
    assert len(nets) == 4 + 8
    floor = {fold: majority_rate_of(evaluated, fold) for fold in {fold for _, fold, _ in nets}}
    below = [
        f"{name} fold {fold}: {acc:.3f} (majority class {floor[fold]:.3f})"
        for name, fold, acc in nets
        if acc < floor[fold] + MARGIN
    ]
    assert not below, f"below the majority class + {MARGIN}: " + "; ".join(below)


def test_every_pruned_net_keeps_a_share_of_its_parents_accuracy(evaluated):
    folds = pd.read_csv(evaluated / "reports" / "pruning_folds.csv")
    pairs = folds.pivot_table(index=["criterion", "fold"], columns="stage", values="accuracy")
    assert len(pairs) == 8
    lost = [
        f"{criterion} fold {fold}: {r.after:.3f} of {r.before:.3f}"
        for (criterion, fold), r in pairs.iterrows()
        if r.after < SHARE * r.before
    ]
    assert not lost, f"pruned nets below {SHARE} of their parent: " + "; ".join(lost)
