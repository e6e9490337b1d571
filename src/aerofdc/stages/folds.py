"""DVC stage `folds`: the cross-validation folds of the SDI store, for both splitters.

Writes data/folds/folds.parquet (columns splitter, fold, window, role; see aerofdc.data.folds) and
reports/folds.csv (windows per splitter, fold and role, and each test part's majority-class
rate). Every later stage reads its folds from this file.
"""

import logging

import numpy as np
import pandas as pd

from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data import folds
from aerofdc.errors import ConfigError
from aerofdc.io import atomic_dir, write_table

log = logging.getLogger(__name__)


def run(cfg: Config) -> None:
    art = Artifacts.of(cfg)
    store = art.sdi
    art.require(store / "meta.parquet", "stack")
    meta = pd.read_parquet(store / "meta.parquet")
    labels = np.load(store / "labels.npy")
    try:
        table = folds.make_folds(meta, cfg.cv.n_folds, cfg.cv.seed, cfg.cv.val_fraction)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    summary = folds.summary(table, labels)
    with atomic_dir(art.folds_dir) as out:
        write_table(table, out / art.folds.name)
    art.reports.mkdir(parents=True, exist_ok=True)
    summary.to_csv(art.report("folds", "summary"), index=False, float_format="%.4f")
    log.info("\n%s", summary.to_string(index=False, float_format="%.3f"))
