"""Structured channel pruning of VGG16-FDC with Torch-Pruning, by four criteria.

- `random`: Torch-Pruning's RandomImportance;
- `l1`, `l2`: the L1 / L2 norm of each filter's own weights (MagnitudeImportance with
  group_reduction "first": the layer whose channels go, not the whole dependency group);
- `taylor`: the paper's Eq. 14-17 (Molchanov et al. 2016), `ActivationTaylorImportance` below:
  per output channel k of layer l, |1/M sum_m dC/dz_{l,m}^(k) z_{l,m}^(k)| over the M positions
  of its feature map, averaged over the samples of several training batches. Torch-Pruning's
  own TaylorImportance scores weight x gradient products over a group: another estimate.
  In vgg16_bn, z is the BatchNorm2d output (the feature map the ReLU sees): the conv's own
  output has an arbitrary per-channel scale and offset that BN removes.

All four are structured (whole channels and neurons go), so the pruned net is smaller and
faster with dense kernels; the paper calls its L1 "unstructured", which would shrink neither.
Every conv and both hidden Linear layers are pruned by the same ratio, but each keeps at least
`min_channels` (a narrow net's 16-channel convs would keep 1 at ratio 0.9: a one-channel
bottleneck); the 10-class layer is never pruned. Torch-Pruning's dependency graph removes each
BatchNorm2d channel with its conv's.

`classifier_ratio` prunes the hidden Linear layers by a ratio of their own. At 224x224 (the
paper's) the last conv's map is 7x7; below that, VGG's adaptive pooling copies a smaller map up
to 7x7, and the first hidden Linear reads each of the last conv's channels 49 times: at 32x32
it holds 78 % of the parameters, and a uniform ratio spends most of a small budget there, on
copies, while the convs keep 4-6 channels.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator

import torch
import torch_pruning as tp
from torch import nn

from aerofdc.config import Config, check
from aerofdc.nets.model import conv_blocks, features_of, head_of, relus_out_of_place

CRITERIA = ("random", "l1", "l2", "taylor")  # the importance of each name: importance_for

__all__ = [
    "CRITERIA",
    "ActivationTaylorImportance",
    "check_pruning",
    "importance_for",
    "prune",
    "prune_as_configured",
]


def _scored_layers(model: nn.Module) -> dict[nn.Conv2d | nn.Linear, nn.Module]:
    """Each pruned layer (every conv, every Linear but the head) -> the module whose output
    is its z: the layer itself, or a conv's BatchNorm2d in vgg16_bn."""
    convs = [m for m in features_of(model) if isinstance(m, nn.Conv2d)]
    linears = [m for m in model.modules() if isinstance(m, nn.Linear)]
    return dict(zip(convs, conv_blocks(model), strict=True)) | {m: m for m in linears[:-1]}


@contextlib.contextmanager
def _out_of_place_relus(model: nn.Module) -> Iterator[None]:
    relus = relus_out_of_place(model)
    try:
        yield
    finally:
        for m in relus:
            m.inplace = True


class ActivationTaylorImportance(tp.importance.Importance):
    """The paper's Taylor criterion (Eq. 17), accumulated by `accumulate` before pruning."""

    def __init__(self) -> None:
        self.sums: dict[nn.Module, torch.Tensor] = {}
        self.samples = 0

    def accumulate(
        self, model: nn.Module, batches: Iterable[tuple[torch.Tensor, torch.Tensor]]
    ) -> None:
        """Add the per-sample |mean_m dC/dz z| of every pruned layer for each (images, labels)
        batch;
        C is the cross-entropy of the batch."""
        layers = _scored_layers(model)

        def keep_output(module: nn.Module, output: torch.Tensor) -> None:
            def on_grad(grad: torch.Tensor) -> None:
                per_sample = (
                    (grad * output).flatten(2).mean(2) if output.dim() == 4 else grad * output
                )
                total = per_sample.detach().abs().sum(0)
                self.sums[module] = self.sums.get(module, 0) + total

            output.register_hook(on_grad)

        was_training = model.training
        model.eval()  # dropout off: score the net that will be pruned, not a random thinning of it
        hooks = [
            z.register_forward_hook(lambda _m, _i, out, layer=layer: keep_output(layer, out))
            for layer, z in layers.items()
        ]
        try:
            with _out_of_place_relus(model):
                for images, labels in batches:
                    model.zero_grad(set_to_none=True)
                    nn.functional.cross_entropy(model(images), labels).backward()
                    self.samples += len(labels)
        finally:
            for h in hooks:
                h.remove()
            model.zero_grad(set_to_none=True)
            model.train(was_training)
        if self.sums and all(not bool(s.any()) for s in self.sums.values()):
            raise RuntimeError(
                "ActivationTaylorImportance: every Taylor score is zero (zero gradients: a dead "
                "net or a zero loss); it cannot rank channels"
            )

    def scores(self, module: nn.Module) -> torch.Tensor:
        if module not in self.sums:
            raise RuntimeError("ActivationTaylorImportance: call accumulate() before pruning")
        return self.sums[module] / self.samples

    @torch.no_grad()
    def __call__(self, group: tp.dependency.Group) -> torch.Tensor:
        dep, idxs = group[0]  # the root: the layer whose output channels the group removes
        return self.scores(dep.target.module)[list(idxs)]


def importance_for(criterion: str) -> tp.importance.Importance:
    if criterion == "random":
        return tp.importance.RandomImportance()
    if criterion in ("l1", "l2"):
        return tp.importance.MagnitudeImportance(
            p=int(criterion[1]), group_reduction="first", normalizer=None
        )
    if criterion == "taylor":
        return ActivationTaylorImportance()
    raise ValueError(
        f"prune.criteria: unknown criterion {criterion!r}; known: {', '.join(CRITERIA)}"
    )


def _layer_ratios(
    model: nn.Module, ratio: float, min_channels: int, classifier_ratio: float
) -> dict[nn.Module, float]:
    """Each pruned layer -> the share of its channels to remove: `ratio` (a hidden Linear:
    `classifier_ratio`), or less where the layer would keep fewer than `min_channels` (it keeps
    all it has when it has no more)."""
    out: dict[nn.Module, float] = {}
    for m in _scored_layers(model):
        width: int = m.out_channels if isinstance(m, nn.Conv2d) else m.out_features
        share = ratio if isinstance(m, nn.Conv2d) else classifier_ratio
        out[m] = min(share, max(0.0, 1 - min_channels / width))
    return out


def prune(
    model: nn.Module,
    importance: tp.importance.Importance,
    ratio: float,
    example: torch.Tensor,
    min_channels: int = 1,
    classifier_ratio: float | None = None,
) -> nn.Module:
    """Remove `ratio` of the channels of every conv and hidden Linear of `model` (in place), or
    `classifier_ratio` of the hidden Linears' neurons where given, each layer keeping at least
    `min_channels`."""
    for name, share in (("pruning ratio", ratio), ("classifier ratio", classifier_ratio)):
        if share is not None and not 0 <= share < 1:
            raise ValueError(f"{name} must lie in [0, 1), got {share}")
    classifier = ratio if classifier_ratio is None else classifier_ratio
    pruner = tp.pruner.BasePruner(
        model,
        example,
        importance=importance,
        pruning_ratio=ratio,
        pruning_ratio_dict=_layer_ratios(model, ratio, min_channels, classifier),
        global_pruning=False,
        iterative_steps=1,
        ignored_layers=[head_of(model)],
    )
    pruner.step()
    return model


def prune_as_configured(
    cfg: Config, model: nn.Module, importance: tp.importance.Importance, ratio: float
) -> nn.Module:
    """`prune` at `ratio` with the profile's `prune.min_channels` and `prune.classifier_ratio`,
    on an input of its `augment.image_size`."""
    size, p = cfg.augment.image_size, cfg.prune
    example = torch.zeros(1, 1, size, size)
    return prune(model, importance, ratio, example, p.min_channels, p.classifier_ratio)


def check_pruning(cfg: Config) -> None:
    """`prune.criteria` name criteria of this module; ConfigError naming the key."""
    for c in cfg.prune.criteria:
        check(
            c in CRITERIA,
            "prune.criteria",
            f"unknown criterion {c!r}; known: {', '.join(CRITERIA)}",
        )
