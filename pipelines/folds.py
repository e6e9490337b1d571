"""DVC stage `folds`: the cross-validation folds of the SDI store, for both splitters.

Writes data/folds/folds.parquet (columns splitter, fold, window, role; see aerofdc.folds) and
reports/folds.csv (windows per splitter, fold and role, and each test part's majority-class
rate). Every later stage reads its folds from this file.
"""

from pathlib import Path

import numpy as np
import pandas as pd

from aerofdc import folds
from aerofdc.config import Config, ConfigError
from aerofdc.io import atomic_dir, write_table
from aerofdc.stage import InputError, run_stage


def make(cfg: Config) -> None:
    store = Path(cfg.paths.data) / "sdi"
    if not (store / "meta.parquet").is_file():
        raise InputError(f"{store / 'meta.parquet'}: missing; run the stack stage first")
    meta = pd.read_parquet(store / "meta.parquet")
    labels = np.load(store / "labels.npy")
    try:
        table = folds.make_folds(meta, cfg.cv.n_folds, cfg.cv.seed, cfg.cv.val_fraction)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    summary = folds.summary(table, labels)
    with atomic_dir(Path(cfg.paths.data) / "folds") as out:
        write_table(table, out / "folds.parquet")
    reports = Path(cfg.paths.reports)
    reports.mkdir(parents=True, exist_ok=True)
    summary.to_csv(reports / "folds.csv", index=False, float_format="%.4f")
    print(summary.to_string(index=False, float_format="%.3f"))


if __name__ == "__main__":
    run_stage("folds", make)
