"""Baselines the VGG16 route must beat, on the same folds (`make generalize`).

- `ShallowSdiCnn`: the prior art the paper improves on (its refs. [AST], [EAAI]: ~80-90 %):
  a shallow CNN trained from scratch on the raw 15 x 31 SDI with 2 x 2 kernels and valid
  convolutions, no inflation.
- `row_features` + gradient boosting: a non-deep baseline on per-row (per-sensor) statistics
  of the window, for scikit-learn's HistGradientBoostingClassifier.
"""

from __future__ import annotations

import numpy as np
from sklearn.ensemble import HistGradientBoostingClassifier
from torch import nn

from aerofdc.data.faults import N_CLASSES


class ShallowSdiCnn(nn.Sequential):
    """Three 2 x 2 valid convolutions (32, 64, 64 channels), one 2 x 2 max-pool, two Linears."""

    def __init__(self, num_classes: int = N_CLASSES):
        super().__init__(
            nn.Conv2d(1, 32, 2),
            nn.ReLU(),  # 15 x 31 -> 14 x 30
            nn.Conv2d(32, 64, 2),
            nn.ReLU(),  # -> 13 x 29
            nn.MaxPool2d(2),  # -> 6 x 14
            nn.Conv2d(64, 64, 2),
            nn.ReLU(),  # -> 5 x 13
            nn.Flatten(),
            nn.Linear(64 * 5 * 13, 128),
            nn.ReLU(),
            nn.Dropout(0.3),
            nn.Linear(128, num_classes),
        )


def row_features(sdi: np.ndarray) -> np.ndarray:
    """Per row of each SDI [N, 15, 31]: mean, std, mean |first difference|, std of the first
    difference, last - first, and the positions of the row's minimum and maximum. [N, 15 * 7]."""
    sdi = np.asarray(sdi, dtype=np.float64)
    diff = np.diff(sdi, axis=2)
    feats = [
        sdi.mean(2),
        sdi.std(2),
        np.abs(diff).mean(2),
        diff.std(2),
        sdi[:, :, -1] - sdi[:, :, 0],
        sdi.argmin(2) / sdi.shape[2],
        sdi.argmax(2) / sdi.shape[2],
    ]
    return np.concatenate(feats, axis=1).astype(np.float32)


def boosting(seed: int = 0) -> HistGradientBoostingClassifier:
    return HistGradientBoostingClassifier(
        max_iter=300,
        learning_rate=0.1,
        early_stopping=True,
        validation_fraction=0.1,
        random_state=seed,
    )
