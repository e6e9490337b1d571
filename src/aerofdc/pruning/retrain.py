"""A fine-tuned parent pruned by one criterion and ratio, then fine-tuned again (the paper's
prune and fine-tune steps): what every Optuna trial and every fold of the prune stage does."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import lightning as L
import torch

from aerofdc.config import Config
from aerofdc.data.datamodule import SdiDataModule
from aerofdc.nets.modelfile import load_model_file
from aerofdc.nets.train import FdcModule, fit
from aerofdc.pruning.prune import importance_for, prune


def prune_and_finetune(
    cfg: Config,
    criterion: str,
    ratio: float,
    parent: Path,
    datamodule: SdiDataModule,
    epochs: int,
    seed: int,
) -> tuple[torch.nn.Module, list[dict[str, float]]]:
    """Load `parent`, prune `ratio` of its channels by `criterion`, fine-tune `epochs` epochs."""
    L.seed_everything(seed, verbose=False)
    net, _ = load_model_file(parent)
    importance = importance_for(criterion)
    if criterion == "taylor":
        datamodule.setup("fit")
        loader = datamodule.train_dataloader()
        importance.accumulate(
            net, (datamodule.images(b) for b in itertools.islice(loader, cfg.prune.taylor_batches))
        )
    size = cfg.augment.image_size
    prune(net, importance, ratio, torch.zeros(1, 1, size, size), cfg.prune.min_channels)
    net.train()  # Lightning keeps each submodule's mode: dropout must be on for fine-tuning
    t = cfg.train
    module = FdcModule(net, dataclasses.replace(t, lr=cfg.prune.lr or t.lr))
    fit(module, datamodule, cfg.runtime, epochs, progress=False)
    return net, module.history
