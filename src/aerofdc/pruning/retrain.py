"""A fine-tuned parent pruned by one criterion and ratio, then fine-tuned again (the paper's
prune and fine-tune steps): what every Optuna trial does briefly (trial_finetune) and every
fold of the prune stage does in full, either optionally distilling the parent into the pruned
net (`prune.distill_weight`; the trials with `tune.distill`)."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import logging
import warnings
from pathlib import Path

import lightning as L
import mlflow
import torch
from lightning.pytorch.callbacks import EarlyStopping
from torch import nn

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config, Train
from aerofdc.data.datamodule import SdiDataModule, datamodule_for
from aerofdc.io import sha256_file
from aerofdc.nets.model import count_parameters
from aerofdc.nets.modelfile import load_model_file
from aerofdc.nets.train import FdcModule, fit
from aerofdc.pruning.prune import importance_for, prune_as_configured

log = logging.getLogger(__name__)


class DistilledModule(FdcModule):
    """FdcModule whose training loss also pulls the net's answers towards a teacher's (the
    unpruned parent): (1 - w) cross-entropy + w T^2 KL(softmax(teacher / T) || softmax(net / T))
    (Hinton et al. 2015; T^2 keeps the soft term's gradients at the hard term's scale)."""

    def __init__(
        self,
        net: nn.Module,
        recipe: Train,
        teacher: nn.Module,
        weight: float,
        t: float,
        taught: dict[bytes, torch.Tensor] | None = None,
    ):
        super().__init__(net, recipe)
        self.teacher, self.weight, self.temperature = teacher.eval(), weight, t
        for p in self.teacher.parameters():
            p.requires_grad_(False)  # the optimiser holds the net's parameters only
        # The frozen teacher's logits are a function of the image, and every epoch shows the
        # same images: each is computed once (the parent's forward pass costs about what the
        # pruned net's training step does); `taught` shares them with other re-trainings.
        self.taught: dict[bytes, torch.Tensor] = {} if taught is None else taught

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


@dataclasses.dataclass(frozen=True)
class Teacher:
    """A parent to distil from, and its answers so far (DistilledModule.taught), shared by
    every trial and re-training of this process that distils it: they show it the same images."""

    net: nn.Module
    taught: dict[bytes, torch.Tensor]


@functools.lru_cache(maxsize=4)  # a prune stage distils one parent per fold
def _answers(parent: Path, sha256: str) -> dict[bytes, torch.Tensor]:
    return {}


def teacher_of(parent: Path) -> Teacher:
    """`parent` as a Teacher with the answers it gave in this process so far. The net is loaded
    each time: building it draws from torch's generator, and the re-training's dropout draws
    after it, so a re-training draws the same whatever ran before it."""
    return Teacher(load_model_file(parent)[0], _answers(parent.resolve(), sha256_file(parent)))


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


class StopAfter(L.Callback):
    """Ends a fit after `epochs` epochs of its longer schedule (validation has run by then)."""

    def __init__(self, epochs: int):
        self.epochs = epochs

    def on_train_epoch_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if trainer.current_epoch + 1 >= self.epochs:
            trainer.should_stop = True


def finetune_pruned(
    cfg: Config,
    net: nn.Module,
    datamodule: SdiDataModule,
    epochs: int,
    teacher: Teacher | None = None,
    stop_after: int | None = None,
) -> list[dict[str, float]]:
    """Fine-tune a pruned net in place for `epochs` (lr `prune.lr`), distilling `teacher` into
    it when given (`prune.distill_*`), stopped after `stop_after` epochs of that schedule when
    given, else early once validation accuracy stalls for `prune.patience` epochs; its
    per-epoch history."""
    net.train()  # Lightning keeps each submodule's mode: dropout must be on for fine-tuning
    p, t = cfg.prune, cfg.train
    recipe = dataclasses.replace(t, lr=p.lr or t.lr)
    weight, temperature = p.distill_weight, p.distill_temperature
    module = (
        FdcModule(net, recipe)
        if teacher is None
        else DistilledModule(net, recipe, teacher.net, weight, temperature, teacher.taught)
    )
    with warnings.catch_warnings():
        if (
            teacher is not None
        ):  # Lightning warns of modules in eval mode: the teacher's, on purpose
            warnings.filterwarnings("ignore", message=r".*module\(s\) in eval mode.*")
        stop: list[L.Callback] = [] if stop_after is None else [StopAfter(stop_after)]
        if stop_after is None and p.patience is not None:  # a trial is cut by StopAfter alone
            stop.append(EarlyStopping("val_acc", mode="max", patience=p.patience))
        fit(module, datamodule, cfg.runtime, epochs, callbacks=stop, progress=False)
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
    teacher = teacher_of(parent) if cfg.prune.distill_weight > 0 else None
    return net, finetune_pruned(cfg, net, datamodule, epochs, teacher)


def trial_distils(cfg: Config) -> bool:
    """Whether a tuning trial distils the parent: `tune.distill` or `tune.prefix`, with prune's
    weight > 0."""
    return (cfg.tune.distill or cfg.tune.prefix) and cfg.prune.distill_weight > 0


def trial_seed(cfg: Config) -> int:
    """The seed a tuning trial prunes and trains under: the stage's own for fold 0 when the
    trial is the start of its re-training (`tune.prefix`), else `tune.seed`."""
    return cfg.train.seed if cfg.tune.prefix else cfg.tune.seed


def trial_finetune(
    cfg: Config, net: nn.Module, datamodule: SdiDataModule, parent: Path
) -> list[dict[str, float]]:
    """A tuning trial's re-training of the pruned `net` on `datamodule` (the trial's share of the
    training windows), distilling `parent` as prune's re-training does when `trial_distils`:
    `tune.epochs` of a schedule of their own, or with `tune.prefix` the first `tune.epochs` of
    prune's (`prune.epochs`); its per-epoch history (aerofdc.pruning.study scores the last
    epoch, make fidelity measures how well that ranks the ratios)."""
    teacher = teacher_of(parent) if trial_distils(cfg) else None
    tu = cfg.tune
    if tu.prefix:
        return finetune_pruned(cfg, net, datamodule, cfg.prune.epochs, teacher, tu.epochs)
    return finetune_pruned(cfg, net, datamodule, tu.epochs, teacher)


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
