"""The `ablate` stage: one setting of `make ablate` (aerofdc.studies.ablation) trains fold 0 of
each splitter in `ablate.splitters` (random: the paper's shuffled windows; grouped: whole flight
segments, where overlapping windows cannot leak) and is scored on that fold's validation part
only. The setting is one MLflow run nested under `tracking.parent_run` and one row file under
`ablate.rows`, named by a digest of what shapes training: a setting already done is read back,
not trained again. Run as `python pipelines/ablate.py [-m] key=value ...` (a Hydra app).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import lightning as L
import mlflow
import torch

from aerofdc import tracking
from aerofdc.config import Config
from aerofdc.data.datamodule import datamodule_for
from aerofdc.data.folds import check_ablate_splitters
from aerofdc.io import write_text
from aerofdc.nets.model import count_parameters, init_weights, vgg16_fdc_of
from aerofdc.nets.train import FdcModule, check_training, fit
from aerofdc.report.ablation import ablation_setting, setting_digest

log = logging.getLogger(__name__)


class _Progress(L.Callback):
    def __init__(self, label: str):
        self.label = label

    def on_validation_epoch_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        assert isinstance(module, FdcModule)  # train_fold0 fits an FdcModule: reads history
        if module.history and not trainer.sanity_checking:
            row = module.history[-1]
            log.info(
                f"{self.label} epoch {row['epoch']}: train acc {row['train_acc']:.3f}, "
                f"val acc {row['val_acc']:.3f}"
            )


def train_fold0(cfg: Config, splitter: str) -> dict[str, float]:
    """Train fold 0 of `splitter`; the last epoch's train and validation accuracy, and seconds."""
    cfg.cv.splitter = splitter
    method, t = cfg.augment.methods[0], cfg.train
    datamodule = datamodule_for(cfg, method, 0, score_test=False)
    L.seed_everything(t.seed, verbose=False)
    net = vgg16_fdc_of(cfg.model)
    init_weights(net, cfg.model.weights)
    module = FdcModule(net, t)
    started = time.perf_counter()
    fit(module, datamodule, cfg.runtime, callbacks=[_Progress(splitter)], progress=False)
    seconds = time.perf_counter() - started
    last = module.history[-1]
    for row in module.history:
        mlflow.log_metrics(
            {f"{splitter}_{k}": v for k, v in row.items() if k != "epoch"}, step=int(row["epoch"])
        )
    return {
        f"{splitter}_val_acc": last["val_acc"],
        f"{splitter}_val_f1": last["val_f1"],
        f"{splitter}_train_acc": last["train_acc"],
        f"{splitter}_seconds": seconds,
        f"{splitter}_train_windows": len(datamodule.windows["train"]),
        "parameters": count_parameters(net),
    }


def run(cfg: Config) -> dict[str, Any]:
    """One setting (every splitter), unless its row exists; returns the row."""
    check_training(cfg)
    check_ablate_splitters(cfg)
    if cfg.runtime.threads:
        torch.set_num_threads(cfg.runtime.threads)
    values = ablation_setting(cfg)
    row_file = Path(cfg.ablate.rows) / f"{setting_digest(values)}.json"
    if row_file.is_file():
        log.info(f"{values['data']}: this setting is done ({row_file})")
        return json.loads(row_file.read_text())
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    row: dict[str, Any] = {"data": values["data"], "setting": json.dumps(values, sort_keys=True)}
    with tracking.stage_run(
        f"ablate data={values['data']}",
        values,
        {"data": values["data"]},
        parent_run_id=cfg.tracking.parent_run,
    ):
        for splitter in cfg.ablate.splitters:
            row.update(train_fold0(cfg, splitter))
            log.info(
                f"{values['data']}: {splitter} val acc {row[f'{splitter}_val_acc']:.3f} "
                f"(train {row[f'{splitter}_train_acc']:.3f}, {row[f'{splitter}_seconds']:.0f} s)"
            )
        mlflow.log_metrics({k: v for k, v in row.items() if isinstance(v, float)})
    write_text(row_file, json.dumps(row, indent=2))
    return row
