"""The seven SDI inflation methods of the paper's Section 4.1, as index maps.

The 15x31 SDI M is duplicated a x b times (a = 14 copies down, b = 7 across for 224:
15*14 = 210 rows, 31*7 = 217 columns) with the paper's three operations (Tile, Repeat,
Flip), then zero-padded to the target size (224: 7 rows top and bottom, 3 columns left,
4 right). For another size the same rule holds: the largest whole duplication that fits,
the padding split with the smaller half first (top, left), as the paper does.

Each method is one precomputed map `index[S, S]` into the flattened SDI (m*n values) plus a
zero cell at index m*n, so inflating a batch is a single gather on the training device
(`inflate`); nothing inflated is ever stored.

Choices where the paper is ambiguous:
- "along the column direction" means down the image (the a = 14 direction) and "along the
  row direction" across it (the b = 7 direction), as in the paper's Tile definition.
- LR_Flip_Tile / LR_Flip_Repeat: M_i = [M, M_lr, M, ..., M] (b blocks across, alternating),
  then Tile (whole M_i, a times down) or Repeat (each row of M_i a times down).
- UD_Flip_Tile / UD_Flip_Repeat: M_i = [M; M_ud; ...; M_ud] (a blocks down, alternating),
  then Tile (whole M_i, b times across) or Repeat (each column of M_i b times across). The
  paper's text for UD_Flip_Repeat repeats UD_Flip_Tile's sentence word for word; we read it as
  the Repeat counterpart, by symmetry with LR_Flip_Repeat.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from aerofdc.config import Config, check
from aerofdc.data.sdi import N_COLUMNS, N_ROWS

if TYPE_CHECKING:  # for the annotations only: inflate imports torch where it runs
    import torch

M_ROWS, N_COLS = N_ROWS, N_COLUMNS  # the SDI's m x n, in the paper's letters

# Paper name of each method, by the config name.
METHODS = {
    "all_tile": "All_Tile",
    "all_repeat": "All_Repeat",
    "all_flip": "All_Flip",
    "lr_flip_tile": "LR_Flip_Tile",
    "lr_flip_repeat": "LR_Flip_Repeat",
    "ud_flip_tile": "UD_Flip_Tile",
    "ud_flip_repeat": "UD_Flip_Repeat",
}


@dataclass(frozen=True)
class Layout:
    """How an m x n SDI fills an S x S image: a copies down, b across, and the padding."""

    size: int
    a: int
    b: int
    top: int
    left: int

    @classmethod
    def for_size(cls, size: int, m: int = M_ROWS, n: int = N_COLS) -> Layout:
        if size < max(m, n):
            raise ValueError(f"image size {size} is smaller than the {m}x{n} SDI")
        a, b = size // m, size // n
        return cls(size, a, b, top=(size - a * m) // 2, left=(size - b * n) // 2)


# How each method fills the image down (a copies) and across (b copies), from the paper's
# three operations: "tile" repeats the whole SDI, "repeat" each element, "flip" alternates
# the SDI and its mirror image (M, M_ud, M, ... down; M, M_lr, M, ... across).
OPERATIONS = {
    "all_tile": ("tile", "tile"),
    "all_repeat": ("repeat", "repeat"),
    "all_flip": ("flip", "flip"),
    "lr_flip_tile": ("tile", "flip"),
    "lr_flip_repeat": ("repeat", "flip"),
    "ud_flip_tile": ("flip", "tile"),
    "ud_flip_repeat": ("flip", "repeat"),
}


def _source(operation: str, k: np.ndarray, copies: int, length: int) -> np.ndarray:
    """SDI row (or column) of each duplicated-image row (or column) k in [0, copies*length)."""
    block, within = k // length, k % length
    if operation == "tile":
        return within
    if operation == "repeat":
        return k // copies
    return np.where(block % 2 == 0, within, length - 1 - within)


def index_map(method: str, size: int = 224) -> np.ndarray:
    """int64 [size, size]: for each output pixel, its index into the flattened 15x31 SDI,
    or 15*31 (the zero cell) in the padding."""
    if method not in METHODS:
        raise ValueError(f"unknown augmentation method {method!r}; known: {', '.join(METHODS)}")
    lay = Layout.for_size(size)
    down, across = OPERATIONS[method]
    rows = _source(down, np.arange(lay.a * M_ROWS), lay.a, M_ROWS)
    cols = _source(across, np.arange(lay.b * N_COLS), lay.b, N_COLS)
    out = np.full((size, size), M_ROWS * N_COLS, dtype=np.int64)
    out[lay.top : lay.top + lay.a * M_ROWS, lay.left : lay.left + lay.b * N_COLS] = (
        rows[:, None] * N_COLS + cols[None, :]
    )
    return out


def inflate(sdi: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Gather a batch of SDIs [B, 15, 31] into images [B, 1, S, S] (torch, on sdi's device).

    `index` is an `index_map` as a torch LongTensor on the same device."""
    import torch

    flat = sdi.reshape(sdi.shape[0], -1)
    flat = torch.cat([flat, flat.new_zeros(flat.shape[0], 1)], dim=1)
    size = index.shape[-1]
    return flat.index_select(1, index.reshape(-1)).reshape(sdi.shape[0], 1, size, size)


def inflate_numpy(sdi: np.ndarray, index: np.ndarray) -> np.ndarray:
    """The same gather in numpy, for figures and checks: [B, 15, 31] -> [B, S, S]."""
    flat = np.concatenate([sdi.reshape(len(sdi), -1), np.zeros((len(sdi), 1), sdi.dtype)], axis=1)
    return flat[:, index]


def to_images(sdi: torch.Tensor, index: torch.Tensor, mean: float, std: float) -> torch.Tensor:
    """Network input from a batch of SDIs [B, 15, 31]: the gather, then the net's normalisation.

    Zero padding becomes (0 - mean) / std, exactly as a black border of a normalised photo.
    Training, evaluation and `detect` all call this, so the three see the same images."""
    return (inflate(sdi, index) - mean) / std


def check_augment(cfg: Config) -> None:
    """`augment`: known methods and an image that holds the SDI; ConfigError naming the key."""
    aug = cfg.augment
    for m in aug.methods:
        check(m in METHODS, "augment.methods", f"unknown method {m!r}; known: {', '.join(METHODS)}")
    check(
        aug.image_size >= max(M_ROWS, N_COLS),
        "augment.image_size",
        f"must be >= {max(M_ROWS, N_COLS)} (the SDI is {M_ROWS}x{N_COLS}), got {aug.image_size}",
    )
