"""VGG16-FDC learns: the smoke profile's net, trained by finetune's own code path (SdiDataModule,
FdcModule, make_trainer), on a small synthetic SDI task that is separable by construction."""

from __future__ import annotations

import time
from pathlib import Path

import lightning as L
import numpy as np
import pandas as pd
import torch

from aerofdc.config import compose, validate
from aerofdc.data.augment import index_map
from aerofdc.data.datamodule import datamodule_for
from aerofdc.data.faults import N_CLASSES, majority_rate
from aerofdc.data.sdi import N_COLUMNS, N_ROWS
from aerofdc.nets.model import build_vgg16_fdc, init_weights
from aerofdc.nets.train import fdc_module, make_trainer

PER_CLASS = {"train": 100, "val": 8, "test": 16}  # windows of each class in each part
EPOCHS = 6  # the smoke profile's 3 reach 0.45-0.99 here, depending on the seed
# Measured (1 thread, shared 2-core machine): test accuracy 0.950-1.000 after 6 epochs over
# train.seed 0-5 (1.000 at seed 0, what the test runs), 12-14 s of training; a net that answers
# one class scores 0.100. 0.9 leaves room for another CPU make.
MIN_TEST_ACC = 0.9
NOISE, STEP = 0.05, 0.5  # each row's noise (standard deviation) and a fault row's step


def synthetic_store(root: Path, seed: int = 0) -> np.ndarray:
    """sdi.npy, labels.npy, folds.parquet and the all_tile map under `root`, as the stack, folds
    and augment stages lay them out: rows of noise about 0.5 in [0, 1] (SDI rows are min-max
    normalised), and for fault class c (1..9) row c - 1 stepped up by STEP from a random column
    on. Returns the labels."""
    rng = np.random.default_rng(seed)
    roles = [role for role, n in PER_CLASS.items() for _ in range(n * N_CLASSES)]
    labels = np.tile(np.arange(N_CLASSES), len(roles) // N_CLASSES)
    sdi = np.clip(rng.normal(0.5, NOISE, (len(labels), N_ROWS, N_COLUMNS)), 0, 1)
    for i, c in enumerate(labels):
        if c:
            onset = rng.integers(5, N_COLUMNS - 5)
            sdi[i, c - 1, onset:] = np.clip(sdi[i, c - 1, onset:] + STEP, 0, 1)
    (root / "sdi").mkdir(parents=True)
    np.save(root / "sdi" / "sdi.npy", sdi.astype(np.float32))
    np.save(root / "sdi" / "labels.npy", labels.astype(np.int64))
    (root / "folds").mkdir()
    folds = pd.DataFrame(
        {"splitter": "random", "fold": 0, "window": np.arange(len(labels)), "role": roles}
    )
    folds.to_parquet(root / "folds" / "folds.parquet")
    (root / "augment").mkdir()
    np.save(root / "augment" / "all_tile.npy", index_map("all_tile", 32))
    return labels


def test_the_smoke_net_learns_a_separable_sdi_task(tmp_path):
    labels = synthetic_store(tmp_path / "data")
    overrides = [f"paths.data={tmp_path / 'data'}", "augment=all_tile", f"train.epochs={EPOCHS}"]
    cfg = validate(compose("smoke", overrides))
    torch.set_num_threads(1)
    t = cfg.train
    # as finetune_fold builds and trains a fold (one process, no files)
    datamodule = datamodule_for(cfg, "all_tile", 0)
    L.seed_everything(t.seed, verbose=False)
    net = build_vgg16_fdc(N_CLASSES, cfg.model.width, cfg.model.arch, cfg.model.dropout)
    init_weights(net, cfg.model.weights)
    module = fdc_module(net, t, seed=t.seed)
    started = time.perf_counter()
    make_trainer(t, progress=False, root=tmp_path).fit(module, datamodule=datamodule)
    seconds = time.perf_counter() - started
    last = module.history[-1]
    floor = majority_rate(labels[datamodule.windows["test"]])
    print(
        f"\nsynthetic task, smoke net ({cfg.model.arch}, width {cfg.model.width}, {t.epochs} "
        f"epochs, {len(datamodule.windows['train'])} training windows): test acc "
        f"{last['test_acc']:.3f} (majority class {floor:.3f}), val acc {last['val_acc']:.3f}, "
        f"{seconds:.1f} s"
    )
    assert len(module.history) == t.epochs
    assert last["test_acc"] >= MIN_TEST_ACC, (
        f"the smoke net scored {last['test_acc']:.3f} on held-out windows of a separable task "
        f"(majority class {floor:.3f}); it must reach {MIN_TEST_ACC}"
    )
