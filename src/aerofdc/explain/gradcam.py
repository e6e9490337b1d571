"""Grad-CAM of a VGG16-FDC and how much of it falls on the injected fault (paper Section 5).

The paper shows Grad-CAM maps of layers 1, 2, 6, 10 and 13 and says the last one "focuses
exclusively around the fault region". Here the fault region is known exactly (the faulty
sensor rows x the columns where the fault is active, `aerofdc.data.sdi.fault_region`) and carried
through the augmentation index map to the inflated image, so that claim becomes two numbers
per map: the relevance mass (the share of the CAM's sum inside the region) and the pointing
game (is the CAM's maximum inside it). A uniform map scores the region's area share on both.

`back_project` folds a CAM on the S x S image back onto the 15 x 31 SDI through the same
index map (each SDI cell collects the CAM of all its copies), so a reader sees which sensor
rows and which seconds the net used.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from pytorch_grad_cam import GradCAM, GradCAMPlusPlus
from pytorch_grad_cam.utils.model_targets import ClassifierOutputTarget
from torch import nn

from aerofdc.config import Config, check
from aerofdc.data.augment import M_ROWS, N_COLS
from aerofdc.nets.model import N_CONVS, conv_blocks, relus_out_of_place

CAM_CLASSES = {"gradcam": GradCAM, "gradcam++": GradCAMPlusPlus}
CAM_TARGETS = ("label", "predicted")  # the class each map explains: the truth, or the answer


def check_gradcam(cfg: Config) -> None:
    """`gradcam.method`, `.target` and `.layers` name what this module builds; ConfigError
    names the key (`gradcam.windows_per_class`'s range is the schema's)."""
    gc = cfg.gradcam
    methods, targets = ", ".join(CAM_CLASSES), ", ".join(CAM_TARGETS)
    check(gc.method in CAM_CLASSES, "gradcam.method", f"unknown {gc.method!r}; known: {methods}")
    check(gc.target in CAM_TARGETS, "gradcam.target", f"unknown {gc.target!r}; known: {targets}")
    check(len(gc.layers) > 0, "gradcam.layers", "no layer configured")
    for layer in gc.layers:
        check(
            1 <= layer <= N_CONVS,
            "gradcam.layers",
            f"VGG16 has conv layers 1..{N_CONVS}, got {layer}",
        )


def conv_layers(net: nn.Module, positions: list[int]) -> list[nn.Module]:
    """Conv layers at 1-based `positions` among a VGG16-FDC's 13 (a pruned net keeps all 13):
    the conv itself, or in vgg16_bn its BatchNorm2d, whose output is the layer's feature map."""
    convs = conv_blocks(net)
    for p in positions:
        if not 1 <= p <= len(convs):
            raise ValueError(f"conv layer {p} outside 1..{len(convs)}")
    return [convs[p - 1] for p in positions]


# VGG16's pooling block of each conv layer: a block-b map has one cell per 2^b x 2^b pixels
BLOCK_OF_CONV = (0, 0, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4)


def resolving_layer(positions: list[int]) -> int | None:
    """The deepest of the 1-based conv `positions` whose map resolves one sensor row.

    Every augmentation method copies the SDI whole, so a sensor row is one pixel row of the
    inflated image at any size; only full-resolution maps (block 0: layers 1 and 2) keep rows
    apart. None when no listed layer does.
    """
    fine = [p for p in positions if BLOCK_OF_CONV[p - 1] == 0]
    return max(fine) if fine else None


def without_inplace(net: nn.Module) -> nn.Module:
    """A copy of `net` whose ReLUs do not work in place.

    pytorch_grad_cam keeps each hooked conv's output; VGG's in-place ReLU would then overwrite
    it with its rectified self and change the map (the pitfall in DESIGN.md).
    """
    net = copy.deepcopy(net)
    relus_out_of_place(net)
    return net.eval()


def layer_cams(
    net: nn.Module,
    images: torch.Tensor,
    classes: np.ndarray,
    positions: list[int],
    method: str = "gradcam",
    batch_size: int = 32,
) -> np.ndarray:
    """CAMs [len(positions), B, S, S] of `images` [B, 1, S, S] for the given class per image.

    One CAM object per layer (a list of layers would be averaged into one map). Each map is
    pytorch_grad_cam's: ReLU, min-max scaled, resized to the input bilinearly, scaled again
    (so each map's maximum is 1 unless it is all zero).
    """
    if method not in CAM_CLASSES:
        raise ValueError(f"unknown CAM method {method!r}; known: {', '.join(CAM_CLASSES)}")
    net = without_inplace(net)
    maps = []
    for layer in conv_layers(net, positions):
        with CAM_CLASSES[method](model=net, target_layers=[layer]) as cam:
            parts = [
                cam(
                    input_tensor=images[i : i + batch_size],
                    targets=[ClassifierOutputTarget(int(c)) for c in classes[i : i + batch_size]],
                )
                for i in range(0, len(images), batch_size)
            ]
        maps.append(np.concatenate(parts))
    return np.stack(maps)


def region_image(region: np.ndarray, index: np.ndarray) -> np.ndarray:
    """The [15, 31] region mask carried through an index map to the inflated [S, S] image
    (the map's padding index M_ROWS * N_COLS is never inside a region)."""
    return np.append(region.ravel(), False)[index]


def relevance_mass(cam: np.ndarray, region: np.ndarray) -> float:
    """Share of the CAM's total inside the region; NaN for an all-zero map (nothing explained)."""
    total = float(cam.sum())
    return float(cam[region].sum()) / total if total > 0 else float("nan")


def pointing_hit(cam: np.ndarray, region: np.ndarray, tol: float = 1e-6) -> float:
    """Pointing game: 1.0 if the CAM's maximum lies in the region, else 0.0; NaN if all zero.

    A maximum shared by several pixels (a coarse map upsampled, or a duplicated image) scores
    the share of them inside the region, i.e. the hit rate of a random tie-break; so a
    uniform map scores the region's area share, as it does on relevance mass.
    """
    peak = cam.max()
    if not peak > 0:
        return float("nan")
    return float(region[cam >= peak - tol].mean())


def back_project(cam: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, float]:
    """A CAM [S, S] summed onto the SDI cells it was copied from: ([15, 31], padding's share).

    Mass is preserved: the grid's sum plus the padding's equals the CAM's sum.
    """
    mass = np.bincount(
        index.ravel(), weights=cam.ravel().astype(np.float64), minlength=M_ROWS * N_COLS + 1
    )
    return mass[:-1].reshape(M_ROWS, N_COLS), float(mass[-1])
