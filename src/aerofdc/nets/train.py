"""Fine-tuning VGG16-FDC on one cross-validation fold with PyTorch Lightning.

`FdcModule` is the paper's recipe (SGD, momentum 0.9, constant lr, cross-entropy, no early
stopping) with the optimiser, a per-step lr schedule (none | onecycle | cosine with linear
warm-up) and label smoothing as config. After every training epoch it scores the validation
and the test part (the paper's protocol: the test part is scored at the end of every epoch)
and appends one row to its history, which travels inside the checkpoint: a resumed fold
keeps every epoch it already trained.

Past one device (finetune only: `make_trainer(distributed=True)`) every process trains a share
of each batch with Lightning's DDP; the epoch's metrics are torchmetrics states summed over the
ranks when computed, so every rank's history holds whole-dataset numbers, and rank 0 alone
writes files (EpochEnd) and logs.
"""

from __future__ import annotations

import logging
import math
import pickle
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, cast

import lightning as L
import torch
from lightning.pytorch.utilities.types import OptimizerLRSchedulerConfig
from torch import nn
from torchmetrics import MeanMetric, MetricCollection
from torchmetrics.classification import MulticlassAccuracy, MulticlassF1Score

from aerofdc.config import Config, Runtime, Train, check
from aerofdc.data.augment import check_augment
from aerofdc.data.datamodule import TEST, VAL, Batch
from aerofdc.data.faults import N_CLASSES
from aerofdc.data.folds import check_splitters
from aerofdc.errors import ConfigError
from aerofdc.io import atomic_file
from aerofdc.killpoints import reached
from aerofdc.nets.model import check_model

OPTIMIZERS = ("sgd", "adam")
# per-step lr schedules (FdcModule.configure_optimizers)
SCHEDULERS = ("none", "onecycle", "cosine")

SPLITS = ("train", "val", "test")
# Lightning strategies finetune runs correctly: ddp starts one process per device (its launcher
# re-runs the command line; under SLURM or torchrun they are started for it), and every process
# runs the whole stage; auto is Lightning's choice (ddp on more than one device).
STRATEGIES = ("auto", "ddp")

# Lightning's start-up banner (accelerators, a cloud-logger tip) and a torch-internal
# deprecation repeat in every fold's log; our own lines say what ran.
logging.getLogger("lightning.pytorch.utilities.rank_zero").setLevel(logging.WARNING)
warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\).*")


class FdcModule(L.LightningModule):
    """A net trained by the recipe of a `Train` section (optimizer, lr, schedule, smoothing,
    channels_last, seed; dataclasses.replace changes single settings, e.g. the shallow
    baseline's own optimiser), with accuracy, macro-F1 and loss per split in `history`."""

    def __init__(self, net: nn.Module, recipe: Train, num_classes: int = N_CLASSES):
        super().__init__()
        self.net, self.recipe = net, recipe
        # ModuleDict keys must not shadow nn.Module attributes ("train" is a method)
        self.metrics = nn.ModuleDict(
            {
                f"{split}_split": MetricCollection(
                    {
                        "acc": MulticlassAccuracy(num_classes, average="micro"),
                        "f1": MulticlassF1Score(num_classes, average="macro"),
                    }
                )
                for split in SPLITS
            }
        )
        self.losses = nn.ModuleDict({f"{split}_split": MeanMetric() for split in SPLITS})
        self.history: list[dict[str, float]] = []

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if self.recipe.channels_last:
            images = images.contiguous(memory_format=torch.channels_last)
        return self.net(images)

    # ModuleDict's items are typed Module; these name what __init__ put there
    def _loss(self, split: str) -> MeanMetric:
        return cast(MeanMetric, self.losses[f"{split}_split"])

    def _metrics(self, split: str) -> MetricCollection:
        return cast(MetricCollection, self.metrics[f"{split}_split"])

    def training_loss(
        self, images: torch.Tensor, logits: torch.Tensor, labels: torch.Tensor
    ) -> torch.Tensor:
        """What training minimises: cross-entropy, label smoothing shaping it (val/test losses
        stay plain cross-entropy)."""
        return nn.functional.cross_entropy(
            logits, labels, label_smoothing=self.recipe.label_smoothing
        )

    def _score(self, split: str, batch: Batch) -> torch.Tensor:
        images, labels = batch
        logits = self(images)
        loss = (
            self.training_loss(images, logits, labels)
            if split == "train"
            else nn.functional.cross_entropy(logits, labels)
        )
        self._loss(split).update(loss.detach(), weight=len(labels))
        self._metrics(split).update(logits.detach(), labels)
        return loss

    def on_train_epoch_start(self) -> None:
        # Dropout draws from the global generator: seeded per epoch, a resumed fold draws the
        # masks the uninterrupted one would (the shuffle is per epoch too: data.EpochShuffle);
        # each DDP rank draws its own masks (rank 0's are those of a single process).
        torch.manual_seed(
            self.recipe.seed * 100_003 + self.current_epoch + 10_007 * self.global_rank
        )

    def training_step(self, batch: Batch, batch_idx: int) -> torch.Tensor:
        loss = self._score("train", batch)
        self.log("loss", loss.detach(), prog_bar=True, on_step=True, on_epoch=False)
        reached("mid_epoch")
        return loss

    def validation_step(self, batch: Batch, batch_idx: int, dataloader_idx: int = 0) -> None:
        self._score({VAL: "val", TEST: "test"}[dataloader_idx], batch)

    def on_validation_epoch_end(self) -> None:
        # Runs after the epoch's last training batch, so the train metrics cover the whole epoch.
        if self.trainer.sanity_checking:
            return
        row: dict[str, float] = {"epoch": self.current_epoch + 1}
        for split in SPLITS:
            loss, metrics = self._loss(split), self._metrics(split)
            if loss.update_count == 0:  # e.g. no test loader: tuning never sees test data
                continue
            row[f"{split}_loss"] = float(loss.compute())
            for name, value in metrics.compute().items():
                row[f"{split}_{name}"] = float(value)
            loss.reset()
            metrics.reset()
        self.history.append(row)
        # for the progress bar; the same on every rank already (sync_dist: Lightning warns without)
        self.log_dict(
            {k: row[k] for k in ("val_acc", "test_acc") if k in row}, prog_bar=True, sync_dist=True
        )

    def _optimizer(self) -> torch.optim.Optimizer:
        r, params = self.recipe, self.net.parameters()
        if r.optimizer == "sgd":
            return torch.optim.SGD(
                params, lr=r.lr, momentum=r.momentum, weight_decay=r.weight_decay
            )
        if r.optimizer == "adam":  # decoupled weight decay (AdamW); Adam's at weight_decay 0
            return torch.optim.AdamW(params, lr=r.lr, weight_decay=r.weight_decay)
        raise ValueError(
            f"train.optimizer: unknown {r.optimizer!r}; known: {', '.join(OPTIMIZERS)}"
        )

    def configure_optimizers(self) -> torch.optim.Optimizer | OptimizerLRSchedulerConfig:
        r, optimizer = self.recipe, self._optimizer()
        if r.scheduler == "none":
            return optimizer
        steps = max(1, int(self.trainer.estimated_stepping_batches))
        schedule: torch.optim.lr_scheduler.LRScheduler
        if r.scheduler == "onecycle":  # lr rises to train.lr over the warm-up share, then anneals
            schedule = torch.optim.lr_scheduler.OneCycleLR(
                optimizer, max_lr=r.lr, total_steps=steps, pct_start=max(r.warmup_fraction, 1e-3)
            )
        elif r.scheduler == "cosine":  # linear warm-up, then cosine decay to zero
            rise = max(1, round(r.warmup_fraction * steps))

            def factor(step: int) -> float:
                if step < rise:
                    return (step + 1) / rise
                return 0.5 * (
                    1 + math.cos(math.pi * min(1.0, (step - rise) / max(1, steps - rise)))
                )

            schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
        else:
            known = ", ".join(SCHEDULERS)
            raise ValueError(f"train.scheduler: unknown {r.scheduler!r}; known: {known}")
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": schedule, "interval": "step"}}

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["aerofdc_history"] = list(self.history)

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        self.history = list(checkpoint.get("aerofdc_history", []))


class EpochEnd(L.Callback):
    """After each epoch: save `last.ckpt` atomically (write, then rename, so a kill mid-write
    leaves the previous checkpoint intact; Lightning's ModelCheckpoint writes in place), then
    hand the epoch's history row to `on_row` (history.csv, MLflow). Under DDP on rank 0 only."""

    def __init__(
        self,
        checkpoint: Path,
        on_row: Callable[[list[dict[str, float]]], None],
        extra: dict[str, Any],
    ):
        self.checkpoint, self.on_row, self.extra = Path(checkpoint), on_row, extra

    def on_train_epoch_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        assert isinstance(module, FdcModule)  # attached to FdcModule fits only: reads history
        if not trainer.is_global_zero:
            # every rank takes part (the save ends in a barrier); Lightning writes on rank 0 only
            trainer.save_checkpoint(self.checkpoint, weights_only=False)
            return
        with atomic_file(self.checkpoint) as tmp:
            trainer.save_checkpoint(
                tmp, weights_only=False
            )  # full state: optimiser, loops, history
        self.on_row(module.history)

    def state_dict(self) -> dict[str, Any]:
        return dict(self.extra)  # e.g. the config fingerprint, checked before resuming


def read_checkpoint_extra(path: Path) -> dict[str, Any] | None:
    """The EpochEnd state saved in a checkpoint, or None when the file is unreadable."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except (
        OSError,
        RuntimeError,
        EOFError,
        ValueError,
        pickle.UnpicklingError,
    ):  # torn or foreign file
        return None
    for key, state in ckpt.get("callbacks", {}).items():
        if key.startswith("EpochEnd"):
            return state
    return None


def table4_accuracy(history: list[dict[str, float]], last: int = 5) -> float:
    """The paper's fold number: mean test accuracy of the last min(`last`, epochs) epochs."""
    tail = history[-min(last, len(history)) :]
    return sum(row["test_acc"] for row in tail) / len(tail)


def make_trainer(
    t: Train,
    rt: Runtime,
    epochs: int | None = None,
    callbacks: Iterable[L.Callback] = (),
    progress: bool = True,
    root: Path | None = None,
    distributed: bool = False,
) -> L.Trainer:
    """A Trainer as every stage uses it, for `epochs` (default `t.epochs`) on `rt`'s accelerator
    at `t`'s precision: no logger (MLflow is written by the stages), no Lightning checkpoints
    (EpochEnd writes them), no sanity validation (it would add a history row), at most
    `t.limit_batches` training batches per epoch when set. One device unless
    `distributed` (finetune): then `t`'s strategy, devices and nodes."""
    return L.Trainer(
        max_epochs=t.epochs if epochs is None else epochs,
        # None: every batch (Lightning's 1.0); a number caps each training epoch's batches
        limit_train_batches=1.0 if t.limit_batches is None else t.limit_batches,
        accelerator=rt.accelerator,
        strategy=t.strategy if distributed else "auto",
        devices=t.devices if distributed else 1,
        num_nodes=t.num_nodes if distributed else 1,
        # SdiDataModule gives each rank its share itself: Lightning's DistributedSampler would
        # pad the test part (scoring some windows twice) and hide EpochShuffle's set_epoch
        use_distributed_sampler=False,
        # a config string: Trainer checks it against its Literal of names when it starts
        precision=resolve_precision(t.precision, rt.accelerator),  # type: ignore[arg-type]
        logger=False,
        enable_checkpointing=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        enable_progress_bar=progress,
        callbacks=list(callbacks),
        default_root_dir=root,
    )


def fit(
    module: FdcModule,
    datamodule: L.LightningDataModule,
    rt: Runtime,
    epochs: int | None = None,
    callbacks: Iterable[L.Callback] = (),
    progress: bool = True,
) -> FdcModule:
    """Train `module` on `datamodule` with make_trainer's Trainer for its recipe; returns
    `module` (its `history` and `net` trained)."""
    make_trainer(module.recipe, rt, epochs, callbacks, progress).fit(module, datamodule=datamodule)
    return module


def _in_hydra_multirun() -> bool:
    """A job of a Hydra multirun, in this process or a launcher's worker (joblib, submitit)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def ddp_rank(t: Train, rt: Runtime) -> int:
    """This process's global rank among those finetune trains with under `t` (0 when it trains
    alone), as Lightning numbers it before fit starts: from the variables of whatever started
    the process (Lightning's own launcher: LOCAL_RANK, NODE_RANK; SLURM: SLURM_PROCID; torchrun:
    RANK). ConfigError where Lightning's launcher would re-run a Hydra multirun in every rank."""
    trainer = make_trainer(t, rt, progress=False, distributed=True)
    environment = getattr(trainer.strategy, "cluster_environment", None)
    launches = (
        trainer.world_size > 1
        and environment is not None
        and not environment.creates_processes_externally
    )
    if launches and _in_hydra_multirun():
        raise ConfigError(
            f"train.strategy: {t.strategy} on {trainer.world_size} processes in a Hydra multirun: "
            "Lightning's launcher would rerun the whole sweep in each; run one job at a time, or "
            "sweep with hydra/launcher=slurm (tasks_per_node = train.devices)"
        )
    return trainer.global_rank


def resolve_precision(precision: str, accelerator: str) -> str:
    """`auto`: bf16-mixed on a CUDA GPU with bf16 units, else fp32 (bf16 is 10-130x slower on
    CPUs without bf16 units, measured here)."""
    if precision != "auto":
        return precision
    gpu = accelerator in ("auto", "gpu", "cuda") and torch.cuda.is_available()
    return "bf16-mixed" if gpu and torch.cuda.is_bf16_supported() else "32-true"


def check_training(cfg: Config) -> None:
    """Every section a training run reads: `augment`, the splitters, `model`, `train`."""
    check_augment(cfg)
    check_splitters(cfg)
    check_model(cfg)
    check_train(cfg)


def check_train(cfg: Config) -> None:
    """`train`: a known optimiser and schedule; ConfigError naming the key."""
    t = cfg.train
    check(
        t.optimizer in OPTIMIZERS,
        "train.optimizer",
        f"unknown {t.optimizer!r}; known: {', '.join(OPTIMIZERS)}",
    )
    check(
        t.scheduler in SCHEDULERS,
        "train.scheduler",
        f"unknown {t.scheduler!r}; known: {', '.join(SCHEDULERS)}",
    )
    check(
        t.strategy in STRATEGIES,
        "train.strategy",
        f"unknown {t.strategy!r}; known: {', '.join(STRATEGIES)}",
    )
    check(
        t.devices == "auto" or (type(t.devices) is int and t.devices >= 1),
        "train.devices",
        f"must be auto or a number >= 1, got {t.devices!r}",
    )
    check(t.num_nodes >= 1, "train.num_nodes", f"must be >= 1, got {t.num_nodes}")
