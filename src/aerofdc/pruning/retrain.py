"""A fine-tuned parent pruned by one criterion and ratio, then fine-tuned again (the paper's
prune and fine-tune steps): what every Optuna trial and every fold of the prune stage does,
the latter optionally distilling the parent into the pruned net (`prune.distill_weight`)."""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import logging
import warnings
from pathlib import Path

import lightning as L
import mlflow
import torch
from torch import nn

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config, Train
from aerofdc.data.datamodule import SdiDataModule, datamodule_for
from aerofdc.nets.model import count_parameters
from aerofdc.nets.modelfile import load_model_file
from aerofdc.nets.train import FdcModule, fit
from aerofdc.pruning.prune import importance_for, prune_as_configured

log = logging.getLogger(__name__)


class DistilledModule(FdcModule):
    """FdcModule whose training loss also pulls the net's answers towards a teacher's (the
    unpruned parent): (1 - w) cross-entropy + w T^2 KL(softmax(teacher / T) || softmax(net / T))
    (Hinton et al. 2015; T^2 keeps the soft term's gradients at the hard term's scale)."""

    def __init__(self, net: nn.Module, recipe: Train, teacher: nn.Module, weight: float, t: float):
        super().__init__(net, recipe)
        self.teacher, self.weight, self.temperature = teacher.eval(), weight, t
        for p in self.teacher.parameters():
            p.requires_grad_(False)  # the optimiser holds the net's parameters only
        # The frozen teacher's logits are a function of the image, and every epoch shows the
        # same images: each is computed once (the parent's forward pass costs about what the
        # pruned net's training step does).
        self.taught: dict[bytes, torch.Tensor] = {}

    def on_train_epoch_start(self) -> None:
        super().on_train_epoch_start()
        self.teacher.eval()  # BatchNorm's running statistics, not the batch's

    @torch.no_grad()
    def teacher_logits(self, images: torch.Tensor) -> torch.Tensor:
        keys = [hashlib.blake2b(x.numpy().tobytes(), digest_size=16).digest() for x in images.cpu()]
        new = [i for i, k in enumerate(keys) if k not in self.taught]
        if new:
            for i, answer in zip(new, self.teacher(images[new]), strict=True):
                self.taught[keys[i]] = answer
        return torch.stack([self.taught[k] for k in keys])

    def training_loss(
        self, images: torch.Tensor, logits: torch.Tensor, labels: torch.Tensor
    ) -> torch.Tensor:
        hard = super().training_loss(images, logits, labels)
        taught = self.teacher_logits(images)
        t = self.temperature
        soft = nn.functional.kl_div(
            nn.functional.log_softmax(logits / t, 1),
            nn.functional.log_softmax(taught / t, 1),
            log_target=True,
            reduction="batchmean",
        )
        return (1 - self.weight) * hard + self.weight * t * t * soft


def pruned_parent(
    cfg: Config,
    criterion: str,
    ratio: float,
    parent: Path,
    datamodule: SdiDataModule,
    seed: int,
) -> nn.Module:
    """`parent` loaded, seeded by `seed` (random pruning draws from it), `ratio` of its channels
    pruned by `criterion`."""
    L.seed_everything(seed, verbose=False)
    net, _ = load_model_file(parent)
    importance = importance_for(criterion)
    if criterion == "taylor":
        datamodule.setup("fit")
        loader = datamodule.train_dataloader()
        importance.accumulate(
            net, (datamodule.images(b) for b in itertools.islice(loader, cfg.prune.taylor_batches))
        )
    return prune_as_configured(cfg, net, importance, ratio)


def finetune_pruned(
    cfg: Config,
    net: nn.Module,
    datamodule: SdiDataModule,
    epochs: int,
    teacher: nn.Module | None = None,
) -> list[dict[str, float]]:
    """Fine-tune a pruned net in place for `epochs` (lr `prune.lr`), distilling `teacher` into
    it when given (`prune.distill_*`); its per-epoch history."""
    net.train()  # Lightning keeps each submodule's mode: dropout must be on for fine-tuning
    p, t = cfg.prune, cfg.train
    recipe = dataclasses.replace(t, lr=p.lr or t.lr)
    weight, temperature = p.distill_weight, p.distill_temperature
    module = (
        FdcModule(net, recipe)
        if teacher is None
        else DistilledModule(net, recipe, teacher, weight, temperature)
    )
    with warnings.catch_warnings():
        if (
            teacher is not None
        ):  # Lightning warns of modules in eval mode: the teacher's, on purpose
            warnings.filterwarnings("ignore", message=r".*module\(s\) in eval mode.*")
        fit(module, datamodule, cfg.runtime, epochs, progress=False)
    return module.history


def prune_and_finetune(
    cfg: Config,
    criterion: str,
    ratio: float,
    parent: Path,
    datamodule: SdiDataModule,
    epochs: int,
    seed: int,
) -> tuple[nn.Module, list[dict[str, float]]]:
    """Load `parent`, prune `ratio` of its channels by `criterion`, fine-tune `epochs` epochs,
    distilling the parent into it when `prune.distill_weight` > 0."""
    net = pruned_parent(cfg, criterion, ratio, parent, datamodule, seed)
    teacher = load_model_file(parent)[0] if cfg.prune.distill_weight > 0 else None
    return net, finetune_pruned(cfg, net, datamodule, epochs, teacher)


class RetrainedNets:
    """A criterion's pruned and re-trained nets, each (fold, ratio) trained once, in an MLflow
    run of its own: the prune stage's search for its `near` net re-trains front nets on fold 0,
    and keeps the ones it then saves."""

    def __init__(self, cfg: Config, criterion: str, method: str):
        self.cfg, self.criterion, self.method = cfg, criterion, method
        self.nets: dict[tuple[int, float], tuple[nn.Module, list[dict[str, float]]]] = {}

    def __call__(self, fold: int, ratio: float) -> tuple[nn.Module, list[dict[str, float]]]:
        """`fold`'s parent pruned at `ratio` and re-trained (prune_and_finetune), and its
        history."""
        if (fold, ratio) in self.nets:
            return self.nets[fold, ratio]
        cfg, criterion, method = self.cfg, self.criterion, self.method
        parent = Artifacts.of(cfg).require_parent(method, fold)
        tags = {
            "criterion": criterion,
            "fold": str(fold),
            "method": method,
            "ratio": f"{ratio:.5f}",
        }
        with tracking.child_run(f"prune {criterion} fold {fold} ratio {ratio:.3f}", tags):
            datamodule = datamodule_for(cfg, method, fold)
            seed = cfg.train.seed + fold
            net, history = prune_and_finetune(
                cfg, criterion, ratio, parent, datamodule, cfg.prune.epochs, seed
            )
            for row in history:
                metrics = {k: v for k, v in row.items() if k != "epoch"}
                mlflow.log_metrics(metrics, step=int(row["epoch"]))
            parameters = count_parameters(net)
            mlflow.log_metrics({"parameters": parameters, "last_val_acc": history[-1]["val_acc"]})
        log.info(
            f"{criterion} fold {fold} ratio {ratio:.3f}: {parameters:,} parameters, "
            f"val acc {history[-1]['val_acc']:.3f}, test acc {history[-1]['test_acc']:.3f}"
        )
        self.nets[fold, ratio] = net, history
        return net, history

    def scores(self, fold: int) -> list[dict[str, float]]:
        """Every net re-trained on `fold` so far, smallest ratio first: ratio, parameters and
        validation accuracy."""
        return [
            {"ratio": r, "parameters": count_parameters(net), "val_acc": history[-1]["val_acc"]}
            for (f, r), (net, history) in sorted(self.nets.items())
            if f == fold
        ]
