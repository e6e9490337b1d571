"""The SDI store as a LightningDataModule: fold windows and the tuning trials' training subset."""

import numpy as np
import pandas as pd

from aerofdc.data.datamodule import SdiDataModule


def tiny_store(tmp_path):
    n = 100
    np.save(tmp_path / "sdi.npy", np.zeros((n, 15, 31), np.float32))
    np.save(tmp_path / "labels.npy", np.arange(n) % 10)
    roles = np.array(["train"] * 80 + ["val"] * 10 + ["test"] * 10)
    pd.DataFrame(
        {"window": np.arange(n), "splitter": "random", "fold": 0, "role": roles}
    ).to_parquet(tmp_path / "folds.parquet")
    return tmp_path


def datamodule(store, **kw):
    return SdiDataModule(
        store,
        store / "folds.parquet",
        None,
        image_size=32,
        splitter="random",
        fold=0,
        batch_size=8,
        eval_batch_size=8,
        mean=0.0,
        std=1.0,
        seed=3,
        **kw,
    )


def test_train_fraction_keeps_a_seeded_subset_of_the_training_part_only(tmp_path):
    store = tiny_store(tmp_path)
    full, quarter = datamodule(store), datamodule(store, train_fraction=0.25)
    assert len(quarter.windows["train"]) == 20
    assert set(quarter.windows["train"]) < set(full.windows["train"])
    assert list(quarter.windows["train"]) == sorted(quarter.windows["train"])
    np.testing.assert_array_equal(
        quarter.windows["train"], datamodule(store, train_fraction=0.25).windows["train"]
    )
    for role in ("val", "test"):
        np.testing.assert_array_equal(quarter.windows[role], full.windows[role])
