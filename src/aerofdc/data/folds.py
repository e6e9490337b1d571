"""Cross-validation folds over the SDI store, by two splitters.

- `random`: the paper's protocol. Windows are shuffled into `n_folds` folds whose sizes differ
  by at most one. Overlapping windows of one flight then sit on both sides of a split.
- `grouped`: whole flight segments (the `segment` column of the stack metadata) go to one
  fold; windows straddling two segments are dropped, so no two windows on opposite sides
  share a second of flight. Segments are dealt to the fold with the fewest windows so far.

For each splitter and test fold, every window has one role: `test` (the fold itself), `val`
(carved from the other folds, never from the test fold; whole segments for `grouped`),
`train`, or `dropped`. The table is long: one row per splitter x fold x window.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pandas as pd

from aerofdc.config import Config, check
from aerofdc.data.faults import majority_rate

SPLITTERS = ("random", "grouped")


def segment_key(meta: pd.DataFrame) -> pd.Series:
    """Each window's flight segment, `<flight>/<segment>`: the unit the grouped splitter (and
    every leak-free split) keeps whole."""
    return meta.flight.astype(str) + "/" + meta.segment.astype(str)


ROLES = ("train", "val", "test", "dropped")


def _random_test_folds(n_windows: int, n_folds: int, rng: np.random.Generator) -> np.ndarray:
    fold = np.empty(n_windows, dtype=np.int64)
    for k, part in enumerate(np.array_split(rng.permutation(n_windows), n_folds)):
        fold[part] = k
    return fold


def _deal_groups(groups: np.ndarray, sizes: np.ndarray, n_bins: int) -> np.ndarray:
    """Bin of each group: largest groups first, each to the bin holding fewest windows."""
    load = np.zeros(n_bins, dtype=np.int64)
    out = np.empty(len(groups), dtype=np.int64)
    for i in np.argsort(-sizes, kind="stable"):
        out[i] = int(np.argmin(load))
        load[out[i]] += sizes[i]
    return out


def _roles_for(
    test_fold: np.ndarray,
    group: np.ndarray | None,
    n_folds: int,
    val_fraction: float,
    rng: np.random.Generator,
) -> list[np.ndarray]:
    """Role arrays, one per test fold; `test_fold` is -1 for dropped windows."""
    roles = []
    for k in range(n_folds):
        role = np.where(test_fold == k, "test", "train").astype(object)
        role[test_fold < 0] = "dropped"
        train = np.flatnonzero(role == "train")
        if group is None:
            val = rng.choice(train, size=round(val_fraction * len(train)), replace=False)
        else:
            names, counts = np.unique(group[train], return_counts=True)
            order = rng.permutation(len(names))
            # whole segments in random order until the target size; at least one segment
            n_val = np.searchsorted(
                np.cumsum(counts[order]), val_fraction * len(train), side="right"
            )
            chosen = names[order][: max(1, n_val)]
            val = train[np.isin(group[train], chosen)]
        role[val] = "val"
        roles.append(role)
    return roles


def make_folds(
    meta: pd.DataFrame, n_folds: int = 5, seed: int = 0, val_fraction: float = 0.1
) -> pd.DataFrame:
    """The fold table (columns splitter, fold, window, role) for the stack metadata `meta`."""
    n = len(meta)
    tables = []
    for splitter in SPLITTERS:
        rng = np.random.default_rng([seed, SPLITTERS.index(splitter)])
        if splitter == "random":
            test_fold, group = _random_test_folds(n, n_folds, rng), None
        else:
            group = segment_key(meta).to_numpy()
            keep = ~meta.straddles.to_numpy()
            names, inverse, sizes = np.unique(group[keep], return_inverse=True, return_counts=True)
            if len(names) < n_folds:
                raise ValueError(
                    f"cv.n_folds: {n_folds} grouped folds need at least {n_folds} flight "
                    f"segments, the store has {len(names)} (shorten sdi.segment_s)"
                )
            test_fold = np.full(n, -1, dtype=np.int64)
            test_fold[keep] = _deal_groups(names, sizes, n_folds)[inverse]
        for k, role in enumerate(_roles_for(test_fold, group, n_folds, val_fraction, rng)):
            tables.append(
                pd.DataFrame(
                    {"splitter": splitter, "fold": k, "window": np.arange(n), "role": role}
                )
            )
    table = pd.concat(tables, ignore_index=True)
    for column, values in (("splitter", SPLITTERS), ("role", ROLES)):
        table[column] = pd.Categorical(table[column], categories=values)
    return table


def windows(table: pd.DataFrame, splitter: str, fold: int, role: str) -> np.ndarray:
    """Sorted window indices with `role` in test fold `fold` of `splitter`."""
    pick = (table.splitter == splitter) & (table.fold == fold) & (table.role == role)
    return np.sort(table.window[pick].to_numpy())


LOAO = "leave-one-aircraft-out"


class Split(NamedTuple):
    """One split the generalize stage scores: its name, splitter and fold in the splits table,
    and the aircraft its test part holds (`all` for the shuffled and grouped folds)."""

    name: str
    splitter: str
    fold: int
    test_aircraft: str


def generalization_splits(
    folds: pd.DataFrame, meta: pd.DataFrame, val_fraction: float, seed: int
) -> tuple[pd.DataFrame, list[Split]]:
    """The splits the generalize stage scores, in the folds table's format, and their list:
    fold 0 of `random` and `grouped`, and splitter `loao` with one fold per aircraft (test:
    that aircraft; validation: a random share of the other aircraft's whole segments; train:
    the rest)."""
    parts = [folds[(folds.splitter.isin(["random", "grouped"])) & (folds.fold == 0)]]
    splits = [Split("random", "random", 0, "all"), Split("grouped", "grouped", 0, "all")]
    rng = np.random.default_rng(seed)
    segment = segment_key(meta)
    for k, aircraft in enumerate(sorted(meta.aircraft.unique())):
        role = np.where(meta.aircraft == aircraft, "test", "train").astype(object)
        others = segment[role == "train"].unique()
        val = rng.choice(others, max(1, round(val_fraction * len(others))), replace=False)
        role[(role == "train") & segment.isin(val).to_numpy()] = "val"
        parts.append(
            pd.DataFrame(
                {"splitter": "loao", "fold": k, "window": np.arange(len(meta)), "role": role}
            )
        )
        splits.append(Split(LOAO, "loao", k, str(aircraft)))
    return pd.concat(parts, ignore_index=True), splits


def summary(table: pd.DataFrame, labels: np.ndarray) -> pd.DataFrame:
    """Windows per splitter, fold and role, and the test part's majority-class rate."""
    counts = (
        table.groupby(["splitter", "fold", "role"], observed=True)
        .size()
        .unstack("role", fill_value=0)
    )
    counts = counts.reindex(columns=list(ROLES), fill_value=0)
    majority = {}
    for (splitter, fold), _ in counts.iterrows():
        test = labels[windows(table, splitter, fold, "test")]
        majority[(splitter, fold)] = majority_rate(test)
    counts["test_majority_rate"] = pd.Series(majority)
    return counts.reset_index()


def check_splitters(cfg: Config) -> None:
    """`cv.splitter` names a splitter of this module; ConfigError names the key."""
    check(
        cfg.cv.splitter in SPLITTERS,
        "cv.splitter",
        f"unknown {cfg.cv.splitter!r}; known: {', '.join(SPLITTERS)}",
    )


def check_ablate_splitters(cfg: Config) -> None:
    """`ablate.splitters` name splitters of this module (`make ablate`; `make params`)."""
    for sp in cfg.ablate.splitters:
        check(sp in SPLITTERS, "ablate.splitters", f"unknown {sp!r}; known: {', '.join(SPLITTERS)}")
