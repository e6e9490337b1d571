"""`aerofdc adapt`: a model fine-tuned on the user's own aircraft, from fault-free logs alone.

Each fault-free log is cut in time: its first `1 - holdout` share trains, the rest is held
out, so no window of one is in the other. The training share is taken as it is and `copies`
times with Table 3's faults injected by the pipeline's own injector (`with_faults`, the seeds
seed, seed + 1, ...), windowed as the detector windows a log (one every second) and labelled by
the stack stage's rule. The net is fine-tuned from MODEL's weights by the profile's recipe at
`prune.lr` (the pruned net's re-training), and the epoch that answers the held-out windows
best is kept (MODEL's own weights when none beats them). The held-out shares, as they are and
with faults injected under a seed of their own, then choose the alarm rule as `aerofdc
calibrate` does. The model file written records what it was adapted on (ModelMeta.adaptation).
"""

from __future__ import annotations

import copy
import dataclasses
import warnings
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import pandas as pd
import torch
from torch import nn
from torch.utils.data import DataLoader

from aerofdc.config import Config
from aerofdc.data.datamodule import Batch, EpochShuffle, WindowDataset
from aerofdc.data.faults import NO_FAULTS
from aerofdc.data.sdi import WINDOW_S, label_windows
from aerofdc.errors import InputError
from aerofdc.io import sha256_file
from aerofdc.logs.calibrate import _rates, calibration_spans, with_faults
from aerofdc.logs.detect import load_detector, log_windows, scored_spans
from aerofdc.logs.flightlog import FlightLog, LogFile
from aerofdc.logs.persistence import Rule, choose, measure
from aerofdc.nets.evaluate import predict
from aerofdc.nets.modelfile import ModelMeta, net_input, save_model_file
from aerofdc.nets.train import FdcModule, fit

Spans = list[tuple[FlightLog, pd.DataFrame]]


@dataclasses.dataclass(frozen=True)
class Adaptation:
    record: dict[str, Any]  # what the new file's ModelMeta.adaptation holds
    within_limit: bool  # False: no rule met the false-alarm limit; the one with fewest taken


def split(log: FlightLog, holdout: float) -> tuple[FlightLog, FlightLog]:
    """(the first 1 - `holdout` of `log`'s time, the rest): two logs that share no window."""
    t = log.time_s
    cut = float(t[0] + (1 - holdout) * (t[-1] - t[0]))
    parts = []
    for name, keep in (("training", t < cut), ("held-out", t >= cut)):
        span = (float(t[keep][0]), float(t[keep][-1])) if keep.any() else (cut, cut)
        gaps = [(a, b) for a, b in log.gaps if b > span[0] and a < span[1]]
        parts.append(FlightLog(Path(f"{log.path} {name}"), t[keep], log.values[keep], gaps))
    return parts[0], parts[1]


def labelled_windows(spans: Spans, min_fault_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(SDIs [N, 15, 31], labels [N]) of every window of `spans`, labelled by the stack
    stage's rule (aerofdc.data.sdi.label_windows)."""
    sdis, labels = [], []
    for log, faults in spans:
        t_end, sdi = log_windows(log)
        sdis.append(sdi)
        labels.append(label_windows(t_end, faults, WINDOW_S, min_fault_s).case.to_numpy())
    return np.concatenate(sdis), np.concatenate(labels)


class Windows(L.LightningDataModule):
    """In-memory training and held-out windows, batched and inflated as SdiDataModule does
    (raw SDIs through the loader, the model file's inflation after transfer)."""

    def __init__(
        self,
        train: tuple[np.ndarray, np.ndarray],
        held_out: tuple[np.ndarray, np.ndarray],
        meta: ModelMeta,
        batch_size: int,
        seed: int,
    ):
        super().__init__()
        self.parts, self.meta = {"train": train, "val": held_out}, meta
        self.batch_size, self.seed = batch_size, seed

    def _loader(self, part: str, shuffle: bool) -> DataLoader:
        sdi, labels = self.parts[part]
        n = len(labels)
        return DataLoader(
            WindowDataset(sdi, labels, np.arange(n)),
            batch_size=self.batch_size,
            sampler=EpochShuffle(n, self.seed) if shuffle else range(n),
            generator=torch.Generator().manual_seed(self.seed),
            num_workers=0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> list[DataLoader]:
        return [self._loader("val", shuffle=False)]

    def on_after_batch_transfer(self, batch: Batch, dataloader_idx: int) -> Batch:
        sdi, labels = batch
        return net_input(sdi, self.meta), labels


class KeepBest(L.Callback):
    """The weights of the epoch with the best held-out accuracy, from `start` (MODEL's)."""

    def __init__(self, net: nn.Module, start: float):
        self.start, self.best, self.epoch = start, start, 0
        self.state = copy.deepcopy(net.state_dict())

    def on_train_epoch_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        assert isinstance(module, FdcModule)
        row = module.history[-1]
        if row["val_acc"] > self.best:
            self.best, self.epoch = row["val_acc"], int(row["epoch"])
            self.state = copy.deepcopy(module.net.state_dict())


def accuracy(net: nn.Module, meta: ModelMeta, windows: tuple[np.ndarray, np.ndarray]) -> float:
    sdi, labels = windows
    return float((predict(net, meta, sdi).argmax(axis=1) == labels).mean())


def shares(
    logs: list[LogFile], holdout: float, block_s: float
) -> tuple[list[FlightLog], list[FlightLog], float]:
    """Each log read and `split`: (training shares, held-out shares, seconds of flight);
    InputError for a log whose shares cannot each hold one `block_s` fault block."""
    train, held, seconds = [], [], 0.0
    for file in logs:
        log = file.read()
        span = float(log.time_s[-1] - log.time_s[0])
        if min(1 - holdout, holdout) * span < block_s:
            need = block_s / min(1 - holdout, holdout)
            raise InputError(
                f"{file.path}: spans {span:g} s; adapt injects one fault per {block_s:g} s block "
                f"into its training and its held-out {holdout:g} share, so a log needs at least "
                f"{need:g} s"
            )
        seconds += span
        a, b = split(log, holdout)
        train.append(a)
        held.append(b)
    return train, held, seconds


def fine_tune(
    net: nn.Module,
    meta: ModelMeta,
    train: tuple[np.ndarray, np.ndarray],
    held: tuple[np.ndarray, np.ndarray],
    cfg: Config,
    epochs: int,
    seed: int,
) -> KeepBest:
    """`net` fine-tuned on `train` by the profile's recipe at `prune.lr`, left with the weights
    of the epoch that answers `held` best (its own when none beats them); what was kept."""
    recipe = dataclasses.replace(
        cfg.train, lr=cfg.prune.lr or cfg.train.lr, epochs=epochs, seed=seed, limit_batches=None
    )
    keep = KeepBest(net, accuracy(net, meta, held))
    net.train()  # dropout on for fine-tuning (a loaded net is in eval mode)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*does not have many workers.*")
        fit(
            FdcModule(net, recipe),
            Windows(train, held, meta, recipe.batch_size, seed),
            cfg.runtime,
            epochs,
            callbacks=[keep],
            progress=False,
        )
    net.load_state_dict(keep.state)
    net.eval()
    return keep


def check_options(epochs: int, copies: int, holdout: float, max_false_alarms: float) -> None:
    for ok, what in (
        (epochs >= 1, f"--epochs {epochs}: at least 1"),
        (copies >= 1, f"--copies {copies}: at least 1"),
        (0 < holdout < 1, f"--holdout {holdout:g}: must lie in (0, 1)"),
        (max_false_alarms >= 0, f"--max-false-alarms-per-hour {max_false_alarms:g}: must be >= 0"),
    ):
        if not ok:
            raise InputError(what)


def adapt(
    model: str,
    logs: list[LogFile],
    out: Path,
    *,
    cfg: Config,
    epochs: int,
    copies: int,
    holdout: float,
    max_false_alarms_per_hour: float,
    seed: int,
) -> Adaptation:
    """Fine-tune `model` on fault-free `logs` and choose its rule (see the module); write the
    model with both to `out`."""
    check_options(epochs, copies, holdout, max_false_alarms_per_hour)
    net, meta = load_detector(model)
    min_fault_s = cfg.sdi.min_fault_s
    train_logs, held_logs, seconds = shares(logs, holdout, cfg.inject.block_s)
    # the training shares once as they are, then `copies` times with faults of seed + k
    train_spans: Spans = [(log, NO_FAULTS) for log in train_logs]
    for k in range(copies):
        train_spans += [with_faults(log, cfg.inject, seed + k) for log in train_logs]
    held_spans = calibration_spans(held_logs, cfg.inject, seed + copies)
    train = labelled_windows(train_spans, min_fault_s)
    held = labelled_windows(held_spans, min_fault_s)
    original = copy.deepcopy(net).eval()
    keep = fine_tune(net, meta, train, held, cfg, epochs, seed)

    scored = scored_spans(net, meta, held_spans, min_fault_s)
    rule, _ = choose(scored, max_false_alarms_per_hour)
    before = measure(Rule.of(meta), scored_spans(original, meta, held_spans, min_fault_s))
    after = measure(rule, scored)
    record = {
        "logs": [{"path": str(f.path), "sha256": sha256_file(f.path)} for f in logs],
        "hours": round(seconds / 3600, 4),
        "seed": seed,
        "copies": copies,
        "holdout": holdout,
        "epochs": epochs,
        "epoch_kept": keep.epoch,  # 0: no epoch beat MODEL's own weights
        "windows": {"train": len(train[1]), "held_out": len(held[1])},
        "held_out_accuracy": {"before": round(keep.start, 4), "after": round(keep.best, 4)},
        "max_false_alarms_per_hour": max_false_alarms_per_hour,
        "replaced": Rule.of(meta).to_dict(),
        "before": _rates(before),
        "after": _rates(after),
    }
    try:
        save_model_file(out, net, meta.replace(persistence=rule.to_dict(), adaptation=record))
    except OSError as err:  # a full disk, no permission
        raise InputError(f"{out}: cannot be written: {err.strerror or err}") from None
    within = bool(after["false_alarms_per_hour"] <= max_false_alarms_per_hour)
    return Adaptation(record, within)
