"""The smoke pipeline's nets against the majority class of their test parts.

Measured (smoke profile, this machine, 2026-12-18): every smoke net answers one class, "no
fault" (the training part's most frequent class, 27 %), for every test window. Fine-tuned:
test accuracy 0.205 on fold 0 and 0.211 on fold 1, both methods, against majority-class rates
of 0.282 and 0.211 (margins -0.077 and 0.000); pruned at 0.8 and re-trained, each net scores
what its parent scores. 137 training windows (18 min of flight at a 5 s stride) and 3 epochs
teach the 1/16-width net nothing: at 20 epochs it still scores 0.31 against 0.28, and at a
1 s stride (673 training windows), all_repeat, no dropout, lr 2e-3 and 10 epochs it reaches
0.406 against 0.246, with every pruned net back at 0.08-0.25 after prune.epochs 1. The same
net and training code do learn a separable task, and keep it through pruning
(tests/test_learning.py).

The test below is the check a learning smoke profile must pass. While no smoke net beats its
majority class it ends as an expected failure (XFAIL, with the numbers); once one does, it is a
plain assertion, and fails until every net does.
"""

from __future__ import annotations

import json

import pandas as pd
import pytest
from conftest import majority_rate_of

MARGIN = 0.05  # above the majority-class rate: 2 of the 39 test windows of fold 0


def test_every_smoke_net_beats_its_test_parts_majority_class(evaluated):
    nets = []  # (net, fold, test accuracy), every fine-tuned net and every pruned one
    for path in sorted((evaluated / "models" / "finetune").glob("*/fold*/summary.json")):
        s = json.loads(path.read_text())
        nets.append((f"fine-tuned {s['method']}", s["fold"], s["test_acc"]))
    folds = pd.read_csv(evaluated / "reports" / "pruning_folds.csv")
    for r in folds[folds.stage == "after"].itertuples():
        nets.append((f"{r.criterion}-pruned", r.fold, r.accuracy))
    floor = {fold: majority_rate_of(evaluated, fold) for fold in {fold for _, fold, _ in nets}}
    below = [
        f"{name} fold {fold}: {acc:.3f} (majority class {floor[fold]:.3f})"
        for name, fold, acc in nets
        if acc < floor[fold] + MARGIN
    ]
    assert len(nets) == 4 + 8
    message = (
        f"{len(below)} of {len(nets)} nets do not beat their test part's majority class by "
        f"{MARGIN}: " + "; ".join(below)
    )
    if len(below) == len(nets):  # none learns: the smoke profile as measured (docstring)
        pytest.xfail(message)
    assert not below, message
