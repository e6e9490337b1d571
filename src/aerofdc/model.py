"""VGG16-FDC: the paper's VGG16 fine-tuned on 1-channel 224 x 224 sensor data images, 10 classes.

The paper takes torchvision's VGG16 (no batch norm), gives the first conv one input channel
(an SDI is a grey-level image, not RGB) and a `num_classes`-way head, and starts from ImageNet
weights. `width` < 1 shrinks every layer for CPU profiles; only width 1.0 can take the
pretrained weights.
"""

from __future__ import annotations

import contextlib
import logging
import socket
from collections import OrderedDict
from pathlib import Path
from urllib.parse import urlparse

import torch
from torch import nn
from torchvision.models import VGG16_Weights
from torchvision.models.vgg import cfgs, make_layers

log = logging.getLogger(__name__)

WEIGHT_SOURCES = ("imagenet", "random", "auto")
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
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, 0.0, 0.01)
            nn.init.zeros_(m.bias)


def build_vgg16_fdc(num_classes: int = 10, width: float = 1.0) -> nn.Module:
    """VGG16-FDC: torchvision's VGG16 layout with a 1-channel first conv and a `num_classes` head.

    At width 1.0 it has 134,300,362 parameters. `width` multiplies every conv's out channels and
    both hidden Linear widths (rounded, at least 1), so CPU profiles train the same architecture.
    """
    convs = [_scale(v, width) for v in cfgs["D"] if v != "M"]
    return build_from_widths(convs, [_scale(HIDDEN, width)] * 2, num_classes)


def build_from_widths(convs: list[int], hidden: list[int], num_classes: int = 10) -> nn.Module:
    """VGG16-FDC with the given 13 conv and 2 hidden Linear widths (a pruned net is one such).

    Built from torchvision's config "D" and `make_layers` (13 convs, 5 max-pools), then
    adaptive avg-pool to 7 x 7 and Linear-ReLU-Dropout-Linear-ReLU-Dropout-Linear, with the
    same state-dict names as `torchvision.models.vgg16` so its ImageNet weights load by name.
    The classifier is built here rather than by `torchvision.models.VGG`, whose hard-wired
    25088 x 4096 Linear would cost ~0.4 GB and ~2 s on every small build.
    """
    if len(convs) != N_CONVS or len(hidden) != 2:
        raise ValueError(f"VGG16-FDC has {N_CONVS} conv and 2 hidden widths, got {len(convs)} and {len(hidden)}")
    widths = iter(convs)
    cfg = [v if v == "M" else next(widths) for v in cfgs["D"]]
    features = make_layers(cfg)
    features[0] = nn.Conv2d(1, cfg[0], kernel_size=3, padding=1)  # grey-level SDI, not RGB
    classifier = nn.Sequential(
        nn.Linear(convs[-1] * 7 * 7, hidden[0]),
        nn.ReLU(inplace=True),
        nn.Dropout(),
        nn.Linear(hidden[0], hidden[1]),
        nn.ReLU(inplace=True),
        nn.Dropout(),
        nn.Linear(hidden[1], num_classes),
    )
    model = nn.Sequential(OrderedDict(
        features=features,
        avgpool=nn.AdaptiveAvgPool2d((7, 7)),
        flatten=nn.Flatten(),
        classifier=classifier,
    ))
    _init_like_torchvision(model)
    return model


def widths_of(model: nn.Module) -> tuple[list[int], list[int]]:
    """The 13 conv and 2 hidden Linear widths of a VGG16-FDC (pruned or not)."""
    convs = [m.out_channels for m in model.features if isinstance(m, nn.Conv2d)]
    linears = [m for m in model.classifier if isinstance(m, nn.Linear)]
    return convs, [m.out_features for m in linears[:-1]]


def count_parameters(model: nn.Module) -> int:
    """Number of scalar parameters (trainable or not)."""
    return sum(p.numel() for p in model.parameters())


def imagenet_cache_path() -> Path:
    """Where torchvision's weights API looks for the VGG16 ImageNet file before downloading."""
    name = Path(urlparse(VGG16_Weights.IMAGENET1K_V1.url).path).name
    return Path(torch.hub.get_dir()) / "checkpoints" / name


def _unavailable_message() -> str:
    return (f"ImageNet weights could not be loaded from torchvision's cache {imagenet_cache_path()}; "
            "model.weights: auto would train from random initialisation")


@contextlib.contextmanager
def _socket_timeout(seconds: float):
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
        ref = build_vgg16_fdc(num_classes=model.classifier[-1].out_features)
    ref_shapes = {k: v.shape for k, v in ref.state_dict().items()}
    shapes = {k: v.shape for k, v in model.state_dict().items()}
    if shapes != ref_shapes:
        raise ValueError("ImageNet weights fit only build_vgg16_fdc(width=1.0)")


def load_imagenet_weights(model: nn.Module) -> str:
    """Load torchvision's VGG16 ImageNet weights into a width-1.0 VGG16-FDC; returns "imagenet".

    The file comes through torchvision's weights API (torch hub cache, else download). The RGB
    first-conv kernel is summed over its input channels: a grey image fed to all three RGB
    inputs gives the same response. The 1000-class head is not loaded; the fresh head stays.
    Raises WeightsUnavailable if the file cannot be obtained, ValueError if shapes differ.
    """
    _check_full_width(model)
    try:
        with _socket_timeout(_DOWNLOAD_TIMEOUT_S):
            state = VGG16_Weights.IMAGENET1K_V1.get_state_dict(progress=False)
    except (OSError, RuntimeError) as err:  # URLError and timeouts are OSErrors
        raise WeightsUnavailable(_unavailable_message()) from err
    state = {k: v for k, v in state.items() if not k.startswith(_HEAD)}
    state["features.0.weight"] = state["features.0.weight"].sum(dim=1, keepdim=True)
    own = model.state_dict()
    wrong = [k for k, v in state.items() if k not in own or own[k].shape != v.shape]
    if wrong or len(state) != len(own) - 2:  # everything but the head's weight and bias
        raise ValueError(f"ImageNet state dict does not fit VGG16-FDC: {wrong or 'missing keys'}")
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
