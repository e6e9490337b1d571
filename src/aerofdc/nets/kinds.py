"""The kinds of model the generalize stage compares on one split, behind one interface: each is
trained on the train and validation windows of a splitter's fold and predicts classes of raw
15 x 31 SDIs.

- `vgg16`: VGG16-FDC with the train recipe on the picked method's inflated images; on the
  `random` splitter the fine-tuned fold-0 net of the pipeline itself (the paper's protocol);
- `shallow_cnn`: the prior art's shallow CNN on the raw SDI, with its own recipe
  (aerofdc.nets.baselines);
- `boosting`: gradient boosting on per-row window statistics.

    kind = KINDS[name](cfg, splits_file, method)
    kind.fit(splitter, fold)
    classes = kind.predict(sdi)
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import nn

from aerofdc.artifacts import Artifacts
from aerofdc.config import Config, check
from aerofdc.data.datamodule import SdiDataModule, read_folds, read_store
from aerofdc.data.folds import windows
from aerofdc.errors import InputError
from aerofdc.nets.baselines import ShallowSdiCnn, boosting, row_features
from aerofdc.nets.evaluate import predict
from aerofdc.nets.model import init_weights, vgg16_fdc_of
from aerofdc.nets.modelfile import ModelMeta, load_model_file
from aerofdc.nets.train import FdcModule, fit


class Kind(ABC):
    """One kind of model on the splits of `splits_file` (the folds table's format) over the
    SDI store of `cfg`, inflated by `method` where the kind takes images."""

    def __init__(self, cfg: Config, splits_file: Path, method: str):
        self.cfg, self.splits_file, self.method = cfg, splits_file, method
        self.art = Artifacts.of(cfg)

    @abstractmethod
    def fit(self, splitter: str, fold: int) -> None:
        """Train on the train (and, for early stopping, validation) windows of the fold."""

    @abstractmethod
    def predict(self, sdi: np.ndarray) -> np.ndarray:
        """Classes [N] of raw SDIs [N, 15, 31]."""

    def _datamodule(self, splitter: str, fold: int, index_file: Path | None) -> SdiDataModule:
        t, m = self.cfg.train, self.cfg.model
        return SdiDataModule(
            self.art.sdi,
            self.splits_file,
            index_file,
            image_size=self.cfg.augment.image_size,
            splitter=splitter,
            fold=fold,
            batch_size=t.batch_size,
            eval_batch_size=self.cfg.runtime.eval_batch_size,
            mean=m.mean,
            std=m.std,
            seed=t.seed,
            score_test=False,
        )

    def _fit(
        self, build: Callable[[], nn.Module], dm: SdiDataModule, epochs: int, **changes: Any
    ) -> nn.Module:
        """The net `build` makes, trained with the train recipe (`changes` override single
        settings). Seeded before it is built: its initial weights are the seed's alone, whatever
        drew from torch's generator earlier in the process."""
        t = self.cfg.train
        L.seed_everything(t.seed, verbose=False)
        module = FdcModule(build(), dataclasses.replace(t, **changes))
        return fit(module, dm, self.cfg.runtime, epochs).net.eval()


def vgg16_epochs(cfg: Config) -> int:
    """The epochs of the VGG16 nets the vgg16 kind trains itself (not the random split's)."""
    g = cfg.generalize
    return cfg.train.epochs if g.vgg16_epochs is None else g.vgg16_epochs


class Vgg16(Kind):
    net: nn.Module
    meta: ModelMeta

    def fit(self, splitter: str, fold: int) -> None:
        cfg = self.cfg
        if splitter == "random":
            # the paper's protocol: the pipeline's own fine-tuned fold-0 net, if it was trained
            # on random folds (models/finetune/<method>/fold0 holds whichever cv.splitter ran)
            path = self.art.require_parent(self.method, 0)
            self.net, self.meta = load_model_file(path)
            if self.meta.splitter != "random":
                raise InputError(
                    f"{path}: trained on {self.meta.splitter!r} folds; the random row needs the "
                    "net of cv.splitter=random (rerun finetune)"
                )
            return
        dm = self._datamodule(splitter, fold, self.art.index_map(self.method))
        self.meta = ModelMeta.of(cfg, self.method)
        self.net = self._fit(self._fresh, dm, vgg16_epochs(cfg))

    def _fresh(self) -> nn.Module:
        net = vgg16_fdc_of(self.cfg.model)
        init_weights(net, self.cfg.model.weights)
        return net

    def predict(self, sdi: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return predict(self.net, self.meta, sdi).argmax(1)


class ShallowCnn(Kind):
    net: nn.Module

    def fit(self, splitter: str, fold: int) -> None:
        g = self.cfg.generalize
        # the prior art's own recipe: Adam at a constant lr, no schedule or smoothing
        self.net = self._fit(
            ShallowSdiCnn,
            self._datamodule(splitter, fold, None),
            g.shallow_epochs,
            optimizer="adam",
            lr=g.shallow_lr,
            weight_decay=0.0,
            scheduler="none",
            label_smoothing=0.0,
        )

    @torch.inference_mode()
    def predict(self, sdi: np.ndarray) -> np.ndarray:
        m = self.cfg.model
        x = (torch.from_numpy(np.ascontiguousarray(sdi, dtype=np.float32)) - m.mean) / m.std
        batches = [self.net(x[i : i + 1000, None]) for i in range(0, len(x), 1000)]
        return torch.cat(batches).argmax(1).numpy()


class Boosting(Kind):
    def fit(self, splitter: str, fold: int) -> None:
        sdi, labels = read_store(self.art.sdi)
        table = read_folds(self.splits_file, len(labels))
        train = np.concatenate([windows(table, splitter, fold, r) for r in ("train", "val")])
        self.model = boosting(self.cfg.train.seed).fit(
            row_features(np.asarray(sdi[train])), labels[train]
        )

    def predict(self, sdi: np.ndarray) -> np.ndarray:
        return self.model.predict(row_features(sdi))


KINDS: dict[str, type[Kind]] = {"vgg16": Vgg16, "shallow_cnn": ShallowCnn, "boosting": Boosting}


def check_kinds(cfg: Config) -> None:
    """`generalize.models` names kinds of KINDS; ConfigError names the key."""
    for name in cfg.generalize.models:
        check(
            name in KINDS, "generalize.models", f"unknown model {name!r}; known: {', '.join(KINDS)}"
        )
