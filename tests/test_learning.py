"""VGG16-FDC learns: the smoke profile's net, trained by finetune's own code path (SdiDataModule,
FdcModule, make_trainer), on a small synthetic SDI task that is separable by construction, and
keeps what it learnt through prune's own pruning and re-training (prune_and_finetune).

A fast check of what tests/test_quality.py checks on the smoke pipeline's own nets, at a size
and a margin that tell a learning net from a broken one in seconds."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import lightning as L
import numpy as np
import pandas as pd
import pytest
import torch

from aerofdc.config import Config, compose, validate
from aerofdc.data.augment import index_map
from aerofdc.data.datamodule import SdiDataModule, datamodule_for
from aerofdc.data.faults import N_CLASSES, majority_rate
from aerofdc.data.sdi import N_COLUMNS, N_ROWS
from aerofdc.nets.model import init_weights, vgg16_fdc_of
from aerofdc.nets.modelfile import ModelMeta, save_model_file
from aerofdc.nets.train import FdcModule, make_trainer
from aerofdc.pruning.prune import CRITERIA
from aerofdc.pruning.retrain import prune_and_finetune, pruned_parent, trial_finetune, trial_seed

PER_CLASS = {"train": 100, "val": 8, "test": 16}  # windows of each class in each part
EPOCHS = 6  # the smoke profile's 30 would cost 5x as long for nothing more to learn here
# Measured (1 thread, shared 2-core machine): test accuracy 0.950-1.000 after 6 epochs over
# train.seed 0-5 at 1/16 width, 1.000 at the smoke profile's 1/8 (seed 0, what the test runs;
# 13 s of training); a net that answers one class scores 0.100. 0.9 leaves room for another
# CPU make.
MIN_TEST_ACC = 0.9
# Pruning: half the channels, then 4 epochs of re-training, at the smoke profile's prune lr.
# Measured share of the parent's test accuracy kept at 1/8 width: 0.981-1.000 over the four
# criteria (seed 0; 0.906-1.000 at 1/16 width); a one-class net keeps 0.100.
RATIO, PRUNE_EPOCHS = 0.5, 4
SHARE = 0.8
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


@dataclass
class Learnt:
    cfg: Config
    datamodule: SdiDataModule
    history: list[dict[str, float]]
    model_file: Path  # the trained net, as finetune saves it
    floor: float  # the test part's majority-class rate
    cfg_overrides: list[str]  # what cfg was composed with over the smoke profile


@pytest.fixture(scope="module")
def learnt(tmp_path_factory) -> Learnt:
    """The smoke net trained on the synthetic task, as finetune_fold trains a fold (one
    process, one thread, no MLflow)."""
    root = tmp_path_factory.mktemp("learning")
    labels = synthetic_store(root / "data")
    overrides = [f"paths.data={root / 'data'}", "augment=all_tile", f"train.epochs={EPOCHS}"]
    cfg = validate(compose("smoke", overrides))
    torch.set_num_threads(1)
    t = cfg.train
    datamodule = datamodule_for(cfg, "all_tile", 0)
    L.seed_everything(t.seed, verbose=False)
    net = vgg16_fdc_of(cfg.model)
    init_weights(net, cfg.model.weights)
    module = FdcModule(net, t)
    started = time.perf_counter()
    make_trainer(t, cfg.runtime, progress=False, root=root).fit(module, datamodule=datamodule)
    seconds = time.perf_counter() - started
    floor = majority_rate(labels[datamodule.windows["test"]])
    print(
        f"\nsynthetic task, smoke net ({cfg.model.arch}, width {cfg.model.width}, {t.epochs} "
        f"epochs, {len(datamodule.windows['train'])} training windows): test acc "
        f"{module.history[-1]['test_acc']:.3f} (majority class {floor:.3f}), {seconds:.1f} s"
    )
    model_file = root / "model.pt"
    save_model_file(
        model_file,
        module.net,
        ModelMeta(
            "all_tile",
            32,
            cfg.model.mean,
            cfg.model.std,
            arch=cfg.model.arch,
            width=cfg.model.width,
            splitter="random",
            fold=0,
        ),
    )
    return Learnt(cfg, datamodule, module.history, model_file, floor, overrides)


def test_the_smoke_net_learns_a_separable_sdi_task(learnt):
    assert len(learnt.history) == learnt.cfg.train.epochs
    acc = learnt.history[-1]["test_acc"]
    assert acc >= MIN_TEST_ACC, (
        f"the smoke net scored {acc:.3f} on held-out windows of a separable task "
        f"(majority class {learnt.floor:.3f}); it must reach {MIN_TEST_ACC}"
    )


@pytest.mark.parametrize("criterion", CRITERIA)
def test_a_pruned_retrained_net_keeps_most_of_its_parents_accuracy(learnt, criterion):
    # as the prune stage prunes a fold at a fixed ratio and re-trains it on the same fold
    _, history = prune_and_finetune(
        learnt.cfg, criterion, RATIO, learnt.model_file, learnt.datamodule, PRUNE_EPOCHS, 0
    )
    parent, pruned = learnt.history[-1]["test_acc"], history[-1]["test_acc"]
    how = f"{criterion}-pruned at ratio {RATIO}, re-trained {PRUNE_EPOCHS} epochs"
    print(f"\n{how}: test acc {parent:.3f} -> {pruned:.3f}")
    assert pruned >= SHARE * parent, (
        f"{how}: test acc {pruned:.3f}, the parent's {parent:.3f} (majority class "
        f"{learnt.floor:.3f}); it must keep {SHARE:.0%} of it"
    )


def test_a_prefix_trial_scores_what_the_full_retraining_scores_after_as_many_epochs(learnt):
    # tune.prefix: the trial is the start of prune's re-training of the same net, so it ranks
    # the ratios as that re-training ranks them after tune.epochs (make fidelity's
    # full_ranks_from_epoch), distilled as it is, the parent's answers shared between the two
    overrides = ["tune.prefix=true", "tune.epochs=2", "prune.epochs=3", "prune.distill_weight=0.5"]
    cfg = validate(compose("smoke", [*learnt.cfg_overrides, *overrides]))
    net = pruned_parent(cfg, "random", RATIO, learnt.model_file, learnt.datamodule, trial_seed(cfg))
    trial = trial_finetune(cfg, net, learnt.datamodule, learnt.model_file)
    _, full = prune_and_finetune(
        cfg, "random", RATIO, learnt.model_file, learnt.datamodule, 3, cfg.train.seed
    )
    assert [row["epoch"] for row in trial] == [1, 2] and len(full) == 3
    assert [row["val_acc"] for row in trial] == [row["val_acc"] for row in full[:2]]
    assert [row["train_loss"] for row in trial] == [row["train_loss"] for row in full[:2]]
