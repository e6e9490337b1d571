"""The SDI store as a LightningDataModule: one cross-validation fold, inflated on the device.

Batches leave the DataLoader as raw 15 x 31 SDIs read from the memory-mapped store; after
they reach the training device, `on_after_batch_transfer` gathers them through the method's
index map into S x S images. Nothing inflated is ever stored (at 224^2 the paper's 112k SDIs
would be 22 GB). Validation loaders are [val, test]: the paper scores the test part at the
end of every epoch, and both parts are seen together after each training epoch.

Under DDP each rank loads its share of every part (the Trainer's own sampler swap is off:
aerofdc.nets.train.make_trainer): the validation and test parts every world-th window, each
window once (the metrics sum over the ranks), the training part every world-th window of the
epoch's one shuffle, wrapped round so every rank steps the same number of batches.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from pathlib import Path

import lightning as L
import numpy as np
import pandas as pd
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data import folds as folds_mod
from aerofdc.data.augment import to_images
from aerofdc.errors import InputError

VAL, TEST = 0, 1  # indices of the validation loaders
Batch = tuple[torch.Tensor, torch.Tensor]  # (SDIs or images, labels)


class WindowDataset(Dataset[tuple[torch.Tensor, int]]):
    """(SDI [15, 31] float32, label) for the chosen window indices of the store."""

    def __init__(self, sdi: np.ndarray, labels: np.ndarray, windows: np.ndarray):
        self.sdi, self.labels, self.windows = sdi, labels, windows

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, int]:
        w = self.windows[i]
        return torch.from_numpy(np.array(self.sdi[w])), int(self.labels[w])


class EpochShuffle(Sampler[int]):
    """A shuffle that is a function of (seed, epoch): a fold resumed at epoch k draws epoch k's
    order, not epoch 1's (Lightning calls `set_epoch` before every training epoch). Rank `rank`
    of `world` DDP ranks takes every world-th index of that order, which is wrapped round to a
    multiple of `world` (DDP needs as many steps on every rank: up to world - 1 windows repeat)."""

    def __init__(self, n: int, seed: int, rank: int = 0, world: int = 1):
        self.n, self.seed, self.epoch = n, seed, 0
        self.rank, self.world = rank, world

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return math.ceil(self.n / self.world)

    def __iter__(self) -> Iterator[int]:
        generator = torch.Generator().manual_seed(self.seed * 100_003 + self.epoch)
        order = torch.randperm(self.n, generator=generator)
        if self.world > 1:
            order = order.repeat(2)[: len(self) * self.world][self.rank :: self.world]
        return iter(order.tolist())


def read_store(store: Path) -> tuple[np.ndarray, np.ndarray]:
    """The memory-mapped SDIs and their labels; InputError names a missing or mismatched file."""
    for name in ("sdi.npy", "labels.npy"):
        if not (store / name).is_file():
            raise InputError(f"{store / name}: missing; run the stack stage first")
    sdi, labels = np.load(store / "sdi.npy", mmap_mode="r"), np.load(store / "labels.npy")
    if sdi.ndim != 3 or len(sdi) != len(labels):
        raise InputError(
            f"{store / 'sdi.npy'}: shape {sdi.shape} does not match {len(labels)} labels"
        )
    return sdi, labels


def read_index_map(path: Path, image_size: int) -> np.ndarray:
    if not path.is_file():
        raise InputError(f"{path}: missing; run the augment stage for this method first")
    index = np.load(path)
    if index.shape != (image_size, image_size):
        raise InputError(
            f"{path}: a {index.shape} map, but augment.image_size is {image_size}; rerun augment"
        )
    return index


def read_folds(path: Path, n_windows: int) -> pd.DataFrame:
    if not path.is_file():
        raise InputError(f"{path}: missing; run the folds stage first")
    table = pd.read_parquet(path)
    if table.window.max() + 1 != n_windows:
        raise InputError(
            f"{path}: made for {table.window.max() + 1} windows, the SDI store has {n_windows}; "
            "rerun folds"
        )
    return table


class SdiDataModule(L.LightningDataModule):
    def __init__(
        self,
        store: Path,
        folds_file: Path,
        index_map_file: Path | None,
        *,
        image_size: int,
        splitter: str,
        fold: int,
        batch_size: int,
        eval_batch_size: int,
        mean: float,
        std: float,
        seed: int,
        score_test: bool = True,
        train_fraction: float = 1.0,
    ):
        super().__init__()
        self.sdi, self.labels = read_store(Path(store))
        table = read_folds(Path(folds_file), len(self.labels))
        self.windows = {
            role: folds_mod.windows(table, splitter, fold, role)
            for role in ("train", "val", "test")
        }
        if train_fraction < 1:  # a seeded subset, in store order (tuning trials train on it)
            train = self.windows["train"]
            keep = np.random.default_rng(seed).choice(
                len(train), max(1, round(train_fraction * len(train))), replace=False
            )
            self.windows["train"] = train[np.sort(keep)]
        for role, w in self.windows.items():
            if len(w) == 0:
                raise InputError(
                    f"{folds_file}: no {role} windows in fold {fold} of splitter {splitter}"
                )
        # no index map: the raw 15 x 31 SDI is the input (the shallow-CNN baseline)
        self.index = (
            None
            if index_map_file is None
            else torch.from_numpy(read_index_map(Path(index_map_file), image_size))
        )
        self.batch_size, self.eval_batch_size = batch_size, eval_batch_size
        self.mean, self.std, self.seed = mean, std, seed
        self.score_test = score_test  # False for tuning: validation only

    def _loader(self, role: str, batch_size: int, shuffle: bool) -> DataLoader:
        # 0 workers: the store is small and in the page cache, and on a 2-core CPU a worker
        # process competes with training (measured: more than 2x slower).
        windows = self.windows[role]
        # this rank's share under DDP (the trainer is attached during fit only)
        rank, world = (
            (self.trainer.global_rank, self.trainer.world_size) if self.trainer else (0, 1)
        )
        if len(windows) < world:  # a rank with nothing to score would never join the sums
            raise InputError(f"{role} part: {len(windows)} windows for {world} DDP ranks")
        sampler: Iterable[int] = (
            EpochShuffle(len(windows), self.seed, rank, world)
            if shuffle
            else range(rank, len(windows), world)
        )
        # A loader's own generator: each iterator draws a seed from it, which would otherwise
        # come from the global generator that dropout uses (and differ on resume).
        return DataLoader(
            WindowDataset(self.sdi, self.labels, windows),
            batch_size=batch_size,
            sampler=sampler,
            generator=torch.Generator().manual_seed(self.seed),
            num_workers=0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", self.batch_size, shuffle=True)

    def val_dataloader(self) -> list[DataLoader]:
        loaders = [self._loader("val", self.eval_batch_size, False)]
        if self.score_test:
            loaders.append(self._loader("test", self.eval_batch_size, False))
        return loaders

    def images(self, batch: Batch) -> Batch:
        """A (SDIs, labels) batch from a loader as network input, on the SDIs' device."""
        return self.on_after_batch_transfer(batch, 0)

    def on_after_batch_transfer(self, batch: Batch, dataloader_idx: int) -> Batch:
        sdi, labels = batch
        if self.index is None:
            return ((sdi - self.mean) / self.std)[:, None], labels
        if self.index.device != sdi.device:
            self.index = self.index.to(sdi.device)
        return to_images(sdi, self.index, self.mean, self.std), labels


def datamodule_for(
    cfg: Config, method: str, fold: int, score_test: bool = True, train_fraction: float = 1.0
) -> SdiDataModule:
    """The SDI store of a Config (`cfg`) as one method x fold of `cfg.cv.splitter` (test part
    scored unless tuning; `train_fraction` < 1 keeps a seeded random subset of the training
    part)."""
    art, t = Artifacts.of(cfg), cfg.train
    return SdiDataModule(
        art.sdi,
        art.folds,
        art.index_map(method),
        image_size=cfg.augment.image_size,
        splitter=cfg.cv.splitter,
        fold=fold,
        batch_size=t.batch_size,
        eval_batch_size=cfg.runtime.eval_batch_size,
        mean=cfg.model.mean,
        std=cfg.model.std,
        seed=t.seed + fold,
        score_test=score_test,
        train_fraction=train_fraction,
    )
