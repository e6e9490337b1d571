"""VGG16-FDC: the paper's VGG16 fine-tuned on 1-channel 224 x 224 sensor data images, 10 classes.

The paper takes torchvision's VGG16 (no batch norm), gives the first conv one input channel
(an SDI is a grey-level image, not RGB) and a `num_classes`-way head, and starts from ImageNet
weights. `arch` "vgg16_bn" is torchvision's other VGG16 layout, a BatchNorm2d after every
conv: the from-scratch recipe of the CPU profiles (a plain 13-conv net from random init
optimises poorly). Both layouts have ImageNet weights in torchvision. `width` < 1 shrinks
every layer for CPU profiles; only width 1.0 can take the pretrained weights.
"""

from __future__ import annotations

import contextlib
import logging
import socket
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import cast
from urllib.parse import urlparse

import torch
from torch import nn
from torchvision.models import VGG16_BN_Weights, VGG16_Weights
from torchvision.models.vgg import cfgs, make_layers

from aerofdc.config import Config, Model, check
from aerofdc.data.faults import N_CLASSES

log = logging.getLogger(__name__)

WEIGHT_SOURCES = ("imagenet", "random", "auto")
ARCHS = ("vgg16", "vgg16_bn")  # torchvision's VGG16 layouts, without and with batch norm
_IMAGENET = {"vgg16": VGG16_Weights.IMAGENET1K_V1, "vgg16_bn": VGG16_BN_Weights.IMAGENET1K_V1}
DROPOUT = 0.5  # torchvision's classifier dropout
HIDDEN = 4096  # VGG16's two hidden Linear widths
N_CONVS = 13
_HEAD = "classifier.6."  # state-dict prefix of the last Linear, here and in torchvision
_DOWNLOAD_TIMEOUT_S = 30.0  # per socket operation: a blackholed network fails instead of hanging


class WeightsUnavailable(RuntimeError):
    """The ImageNet weights could neither be read from torch hub's cache nor downloaded."""


def _scale(channels: int, width: float) -> int:
    return max(1, round(channels * width))


def _init_like_torchvision(model: nn.Module) -> None:
    """torchvision's VGG init: Kaiming-normal (fan-out) convs, N(0, 0.01) Linears, zero biases."""
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            if m.bias is not None:  # make_layers' convs have one; a Conv2d may not
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, 0.0, 0.01)
            nn.init.zeros_(m.bias)


def _check_arch(arch: str) -> None:
    if arch not in ARCHS:
        raise ValueError(f"model.arch: unknown {arch!r}; known: {', '.join(ARCHS)}")


def build_vgg16_fdc(
    num_classes: int = 10, width: float = 1.0, arch: str = "vgg16", dropout: float = DROPOUT
) -> nn.Module:
    """VGG16-FDC: torchvision's VGG16 layout with a 1-channel first conv and a `num_classes` head.

    At width 1.0 it has 134,300,362 parameters (vgg16_bn: 134,308,810). `width` multiplies every
    conv's out channels and both hidden Linear widths (rounded, at least 1), so CPU profiles
    train the same architecture.
    """
    _check_arch(arch)
    convs = [_scale(v, width) for v in cfgs["D"] if v != "M"]
    return build_from_widths(
        convs, [_scale(HIDDEN, width)] * 2, num_classes, arch == "vgg16_bn", dropout
    )


def vgg16_fdc_of(m: Model) -> nn.Module:
    """A fresh VGG16-FDC (torchvision's init) of the `model` section, for the ten cases."""
    return build_vgg16_fdc(N_CLASSES, m.width, m.arch, m.dropout)


def build_from_widths(
    convs: list[int],
    hidden: list[int],
    num_classes: int = 10,
    batch_norm: bool = False,
    dropout: float = DROPOUT,
) -> nn.Module:
    """VGG16-FDC with the given 13 conv and 2 hidden Linear widths (a pruned net is one such).

    Built from torchvision's config "D" and `make_layers` (13 convs, with `batch_norm` a
    BatchNorm2d after each, 5 max-pools), then adaptive avg-pool to 7 x 7 and
    Linear-ReLU-Dropout-Linear-ReLU-Dropout-Linear, with the same state-dict names as
    `torchvision.models.vgg16` (`vgg16_bn`) so its ImageNet weights load by name.
    The classifier is built here rather than by `torchvision.models.VGG`, whose hard-wired
    25088 x 4096 Linear would cost ~0.4 GB and ~2 s on every small build.
    """
    if len(convs) != N_CONVS or len(hidden) != 2:
        raise ValueError(
            f"VGG16-FDC has {N_CONVS} conv and 2 hidden widths, got {len(convs)} and {len(hidden)}"
        )
    widths = iter(convs)
    cfg = [v if v == "M" else next(widths) for v in cfgs["D"]]
    features = make_layers(cfg, batch_norm=batch_norm)
    features[0] = nn.Conv2d(1, cfg[0], kernel_size=3, padding=1)  # grey-level SDI, not RGB
    classifier = nn.Sequential(
        nn.Linear(convs[-1] * 7 * 7, hidden[0]),
        nn.ReLU(inplace=True),
        nn.Dropout(dropout),
        nn.Linear(hidden[0], hidden[1]),
        nn.ReLU(inplace=True),
        nn.Dropout(dropout),
        nn.Linear(hidden[1], num_classes),
    )
    model = nn.Sequential(
        OrderedDict(
            features=features,
            avgpool=nn.AdaptiveAvgPool2d((7, 7)),
            flatten=nn.Flatten(),
            classifier=classifier,
        )
    )
    _init_like_torchvision(model)
    return model


# torch types a submodule reached as an attribute as `Tensor | Module`; these three name what
# build_from_widths put there, once.
def features_of(model: nn.Module) -> nn.Sequential:
    """The 13 convs (with their ReLUs, max-pools and, in vgg16_bn, BatchNorm2ds) of a VGG16-FDC."""
    return cast(nn.Sequential, model.features)


def classifier_of(model: nn.Module) -> nn.Sequential:
    """Linear-ReLU-Dropout-Linear-ReLU-Dropout-Linear of a VGG16-FDC."""
    return cast(nn.Sequential, model.classifier)


def head_of(model: nn.Module) -> nn.Linear:
    """The `num_classes`-way last Linear of a VGG16-FDC."""
    return cast(nn.Linear, classifier_of(model)[-1])


def widths_of(model: nn.Module) -> tuple[list[int], list[int]]:
    """The 13 conv and 2 hidden Linear widths of a VGG16-FDC (pruned or not)."""
    convs = [m.out_channels for m in features_of(model) if isinstance(m, nn.Conv2d)]
    linears = [m for m in classifier_of(model) if isinstance(m, nn.Linear)]
    return convs, [m.out_features for m in linears[:-1]]


def has_batch_norm(model: nn.Module) -> bool:
    """Whether a VGG16-FDC is the vgg16_bn layout."""
    return any(isinstance(m, nn.BatchNorm2d) for m in features_of(model))


def arch_of(model: nn.Module) -> str:
    return "vgg16_bn" if has_batch_norm(model) else "vgg16"


def dropout_of(model: nn.Module) -> float:
    return next(m.p for m in classifier_of(model) if isinstance(m, nn.Dropout))


def conv_blocks(model: nn.Module) -> list[nn.Module]:
    """Each conv layer's output before its ReLU: the conv itself, or its BatchNorm2d in vgg16_bn.

    This is the feature map z of conv layer l that the Taylor criterion and Grad-CAM read:
    with batch norm the conv's own output has an arbitrary scale and offset, the BN output
    is what the ReLU and every later layer see.
    """
    layers = list(features_of(model))
    blocks: list[nn.Module] = []
    for i, m in enumerate(layers):
        if isinstance(m, nn.Conv2d):
            follows = layers[i + 1] if i + 1 < len(layers) else None
            blocks.append(follows if isinstance(follows, nn.BatchNorm2d) else m)
    return blocks


def relus_out_of_place(net: nn.Module) -> list[nn.ReLU]:
    """Turn `net`'s in-place ReLUs out of place and return them: a hook that keeps a layer's
    output z (Grad-CAM, the Taylor criterion) would otherwise see it overwritten by relu(z)."""
    turned = [m for m in net.modules() if isinstance(m, nn.ReLU) and m.inplace]
    for m in turned:
        m.inplace = False
    return turned


def count_parameters(model: nn.Module) -> int:
    """Number of scalar parameters (trainable or not)."""
    return sum(p.numel() for p in model.parameters())


def imagenet_cache_path(arch: str = "vgg16") -> Path:
    """Where torchvision's weights API looks for the ImageNet file of `arch` before downloading."""
    _check_arch(arch)
    name = Path(urlparse(_IMAGENET[arch].url).path).name
    return Path(torch.hub.get_dir()) / "checkpoints" / name


def _unavailable_message(arch: str) -> str:
    return (
        "ImageNet weights could not be loaded from torchvision's cache "
        f"{imagenet_cache_path(arch)}; "
        "model.weights: auto would train from random initialisation"
    )


@contextlib.contextmanager
def _socket_timeout(seconds: float) -> Iterator[None]:
    """torch.hub opens its download with no timeout, i.e. the process-wide socket default."""
    old = socket.getdefaulttimeout()
    socket.setdefaulttimeout(seconds)
    try:
        yield
    finally:
        socket.setdefaulttimeout(old)


def _check_full_width(model: nn.Module) -> None:
    """Raise ValueError unless `model` has width-1.0 shapes (head aside); costs no memory."""
    with torch.device("meta"):
        ref = build_vgg16_fdc(num_classes=head_of(model).out_features, arch=arch_of(model))
    ref_shapes = {k: v.shape for k, v in ref.state_dict().items()}
    shapes = {k: v.shape for k, v in model.state_dict().items()}
    if shapes != ref_shapes:
        raise ValueError("ImageNet weights fit only build_vgg16_fdc(width=1.0)")


def load_imagenet_weights(model: nn.Module) -> str:
    """Load torchvision's VGG16 (or VGG16-BN) ImageNet weights into a width-1.0 VGG16-FDC of
    that layout; returns "imagenet".

    The file comes through torchvision's weights API (torch hub cache, else download). The RGB
    first-conv kernel is summed over its input channels: a grey image fed to all three RGB
    inputs gives the same response. The 1000-class head is not loaded; the fresh head stays.
    Raises WeightsUnavailable if the file cannot be obtained, ValueError if shapes differ.
    """
    _check_full_width(model)
    arch = arch_of(model)
    try:
        with _socket_timeout(_DOWNLOAD_TIMEOUT_S):
            state = _IMAGENET[arch].get_state_dict(progress=False)
    except (OSError, RuntimeError) as err:  # URLError and timeouts are OSErrors
        raise WeightsUnavailable(_unavailable_message(arch)) from err
    state = {k: v for k, v in state.items() if not k.startswith(_HEAD)}
    state["features.0.weight"] = state["features.0.weight"].sum(dim=1, keepdim=True)
    own = model.state_dict()
    wrong = [k for k, v in state.items() if k not in own or own[k].shape != v.shape]
    # everything but the head must load; BN counters are absent from torchvision's older files
    missing = [
        k
        for k in own
        if k not in state and not k.startswith(_HEAD) and not k.endswith("num_batches_tracked")
    ]
    if wrong or missing:
        raise ValueError(f"ImageNet state dict does not fit VGG16-FDC: {wrong or missing}")
    model.load_state_dict(state, strict=False)
    return "imagenet"


def init_weights(model: nn.Module, source: str) -> str:
    """Initialise `model` from `source` ("imagenet", "random" or "auto"); returns what was used.

    "imagenet" must load (else WeightsUnavailable); "random" keeps the model's fresh init;
    "auto" tries ImageNet and falls back to random with a logged warning, e.g. offline.
    """
    if source not in WEIGHT_SOURCES:
        raise ValueError(f"model weights source must be one of {WEIGHT_SOURCES}, got {source!r}")
    if source == "random":
        return "random"
    if source == "imagenet":
        return load_imagenet_weights(model)
    try:
        return load_imagenet_weights(model)
    except WeightsUnavailable as err:
        log.warning("%s", err)
        return "random"


def check_model(cfg: Config) -> None:
    """`model`: a known layout and a weight source that fits the width; ConfigError names
    the key."""
    m = cfg.model
    check(m.arch in ARCHS, "model.arch", f"unknown {m.arch!r}; known: {', '.join(ARCHS)}")
    check(
        m.weights in WEIGHT_SOURCES,
        "model.weights",
        f"unknown {m.weights!r}; known: {', '.join(WEIGHT_SOURCES)}",
    )
    check(
        m.weights == "random" or m.width == 1,
        "model.weights",
        f"ImageNet weights fit only model.width 1.0, got {m.width}; use model.weights: random",
    )
