"""Model files: a VGG16-FDC (pruned or not) as its widths, its metadata and a plain state dict.

A pruned VGG16-FDC is fully described by its 13 conv and 2 hidden widths, its layout
(batch norm or not) and its dropout, so a file holds those, the metadata later stages and
`detect` need (ModelMeta: augmentation method, image size, class
names, normalisation, ...) and the state dict: it loads with `torch.load(weights_only=True)`
into a rebuilt net, without Lightning or the pruning code.
"""

from __future__ import annotations

import dataclasses
import functools
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from aerofdc.config import Config
from aerofdc.data.augment import index_map, to_images
from aerofdc.data.faults import CLASS_NAMES
from aerofdc.io import atomic_file
from aerofdc.nets.model import (
    DROPOUT,
    build_from_widths,
    dropout_of,
    has_batch_norm,
    head_of,
    widths_of,
)

FORMAT = "aerofdc.vgg16_fdc/1"


@dataclass(frozen=True)
class ModelMeta:
    """What a model file says of its net beyond the weights. The first four make its input
    (net_input); the rest say where it was trained and what it became."""

    augment_method: str  # aerofdc.data.augment.METHODS
    image_size: int
    mean: float  # the input normalisation
    std: float
    class_names: tuple[str, ...] = ()
    arch: str = "vgg16"
    width: float = 1.0
    weights: str = "random"  # where training started: imagenet | random
    splitter: str | None = None  # the folds it was trained on
    fold: int | None = None
    criterion: str | None = None  # a pruned net's: its criterion, ratio and parent model file
    ratio: float = 0.0
    parent: str | None = None
    persistence: dict[str, float] | None = None  # detector rule {k, n, threshold} (prune)
    # the user's fault-free logs (SHA-256, hours), seed and rates of `aerofdc calibrate`, which
    # chose `persistence` again, and of `aerofdc adapt`, which also fine-tuned the weights
    calibration: dict[str, Any] | None = None
    adaptation: dict[str, Any] | None = None

    @classmethod
    def of(cls, cfg: Config, method: str, **where: Any) -> ModelMeta:
        """The metadata of a net `cfg` trains on `method`'s images; `where`: weights, splitter,
        fold."""
        m = cfg.model
        return cls(
            *(method, cfg.augment.image_size, m.mean, m.std, CLASS_NAMES, m.arch, m.width),
            **where,
        )

    def replace(self, **changes: Any) -> ModelMeta:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain values, as a model file stores them (torch.load(weights_only=True) reads them)."""
        return {**dataclasses.asdict(self), "class_names": list(self.class_names)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> ModelMeta:
        """A stored metadata dict; TypeError names an unknown key or a missing one."""
        return cls(**{**values, "class_names": tuple(values.get("class_names", ()))})


def save_model_file(path: str | Path, model: nn.Module, meta: ModelMeta) -> None:
    """Write `model` and its `meta` atomically."""
    convs, hidden = widths_of(model)
    payload = {
        "format": FORMAT,
        "conv_widths": convs,
        "hidden_widths": hidden,
        "batch_norm": has_batch_norm(model),
        "dropout": dropout_of(model),
        "num_classes": head_of(model).out_features,
        "metadata": meta.to_dict(),
        "state_dict": {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()},
    }
    # to a file object, not a path: given a path, torch names the archive's records after the
    # file (here the temporary one, with the writer's pid), and the bytes differ run to run
    with atomic_file(path) as tmp, tmp.open("wb") as out:
        torch.save(payload, out)


def load_model_file(path: str | Path) -> tuple[nn.Module, ModelMeta]:
    """The rebuilt net (eval mode, CPU) and its metadata; ValueError names a file that is not
    one."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError, pickle.UnpicklingError) as err:  # torn, foreign pickle
        raise ValueError(
            f"{path}: not a readable model file ({str(err).splitlines()[0]})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path}: not an aerofdc model file (format {FORMAT!r} expected)")
    try:
        # files written before vgg16_bn existed hold neither key: plain VGG16, torchvision's dropout
        model = build_from_widths(
            payload["conv_widths"],
            payload["hidden_widths"],
            payload["num_classes"],
            payload.get("batch_norm", False),
            payload.get("dropout", DROPOUT),
        )
        model.load_state_dict(payload["state_dict"])
        meta = ModelMeta.from_dict(payload["metadata"])
    except (KeyError, TypeError, RuntimeError) as err:  # a key missing, weights of other widths
        raise ValueError(f"{path}: a damaged model file: {str(err).splitlines()[0]}") from None
    return model.eval(), meta


@functools.lru_cache(maxsize=8)
def _index(method: str, size: int) -> torch.Tensor:
    return torch.from_numpy(index_map(method, size))  # read only: to_images gathers through it


def net_input(sdi: np.ndarray | torch.Tensor, meta: ModelMeta) -> torch.Tensor:
    """SDIs [N, 15, 31] as the images [N, 1, S, S] the net of a model file's `meta` was trained
    on: inflated by its augmentation method to its image size, normalised by its mean and std."""
    x = (
        sdi
        if isinstance(sdi, torch.Tensor)
        else torch.from_numpy(np.ascontiguousarray(sdi, dtype=np.float32))
    )
    return to_images(x, _index(meta.augment_method, meta.image_size), meta.mean, meta.std)
