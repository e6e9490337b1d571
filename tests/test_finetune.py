"""Fine-tuning on the smoke profile: loss falls, history and model files, resume, MLflow."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
from pathlib import Path

import lightning as L
import pandas as pd
import pytest
import torch
from conftest import majority_rate_of, mlflow_runs, run_pipeline_script

from aerofdc.config import compose, validate
from aerofdc.data.datamodule import datamodule_for
from aerofdc.data.faults import N_CLASSES
from aerofdc.nets.model import vgg16_fdc_of
from aerofdc.nets.modelfile import load_model_file
from aerofdc.nets.train import EpochEnd, FdcModule, make_trainer

FOLD = Path("models/finetune/all_tile/fold0")


def finetune(work: Path, *overrides: str) -> subprocess.CompletedProcess:
    return run_pipeline_script("finetune", "augment=all_tile", "cv.fold=0", *overrides, cwd=work)


@pytest.fixture(scope="module")
def trained(smoke_run, tmp_path_factory) -> Path:
    """A copy of the smoke data with all_tile fold 0 trained for 4 epochs."""
    work = tmp_path_factory.mktemp("finetune")
    shutil.copytree(smoke_run / "data", work / "data")
    done = finetune(work, "train.epochs=4")
    assert done.returncode == 0, done.stdout + done.stderr
    return work


def test_training_loss_falls_and_history_has_every_epoch(trained):
    history = pd.read_csv(trained / FOLD / "history.csv")
    assert list(history.epoch) == [1, 2, 3, 4]
    assert history.train_loss.iloc[-1] < history.train_loss.iloc[0]
    summary = json.loads((trained / FOLD / "summary.json").read_text())
    for split in ("val", "test"):  # each epoch's accuracy a count of the part's windows
        right = history[f"{split}_acc"] * summary[f"{split}_windows"]
        assert (right - right.round()).abs().max() < 1e-4, split


def test_summary_holds_the_papers_fold_number(trained):
    summary = json.loads((trained / FOLD / "summary.json").read_text())
    history = pd.read_csv(trained / FOLD / "history.csv")
    assert summary["table4_test_acc"] == pytest.approx(history.test_acc.tail(4).mean())
    assert summary["weights"] == "random" and summary["splitter"] == "random"
    assert summary["test_majority_rate"] == pytest.approx(majority_rate_of(trained, 0))
    assert (trained / FOLD / "curves.png").stat().st_size > 10_000


def test_model_file_loads_weights_only_into_a_rebuilt_net(trained):
    model, meta = load_model_file(trained / FOLD / "model.pt")
    assert (
        meta.augment_method == "all_tile"
        and meta.image_size == 32
        and len(meta.class_names) == N_CLASSES
    )
    with torch.no_grad():
        assert model(torch.zeros(2, 1, 32, 32)).shape == (2, N_CLASSES)


def test_mlflow_holds_a_parent_and_a_nested_run_with_tags(trained):
    from mlflow.tracking import MlflowClient

    runs = mlflow_runs(trained, "tags.method = 'all_tile'")
    assert len(runs) == 1
    child = runs[0]
    tags = child.data.tags
    assert tags["fold"] == "0" and tags["weights"] == "random" and tags["stage"] == "finetune"
    assert len(tags["git_commit"]) > 0
    summary = json.loads((trained / FOLD / "summary.json").read_text())
    for key in ("test_acc", "val_acc", "table4_test_acc"):
        logged = child.data.metrics[key if key == "table4_test_acc" else f"last_{key}"]
        assert logged == pytest.approx(summary[key]), key
    client = MlflowClient(tracking_uri=f"sqlite:///{trained / 'mlflow.db'}")
    assert client.get_run(tags["mlflow.parentRunId"]).data.tags["stage"] == "finetune"
    history = client.get_metric_history(child.info.run_id, "val_acc")
    assert [m.step for m in history] == [1, 2, 3, 4]


def test_a_changed_config_starts_the_fold_afresh(trained, tmp_path):
    shutil.copytree(trained / "data", tmp_path / "data")
    shutil.copytree(trained / "models", tmp_path / "models")
    done = finetune(tmp_path, "train.epochs=4", "train.lr=0.002")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "starts afresh" in done.stdout and "resuming" not in done.stdout
    old = pd.read_csv(trained / FOLD / "history.csv")
    new = pd.read_csv(tmp_path / FOLD / "history.csv")
    assert len(new) == 4 and not new.train_loss.equals(old.train_loss)


def test_same_config_again_resumes_the_finished_fold_without_training(trained, tmp_path):
    shutil.copytree(trained / "data", tmp_path / "data")
    shutil.copytree(trained / "models", tmp_path / "models")
    done = finetune(tmp_path, "train.epochs=4")
    assert done.returncode == 0 and "resuming from" in done.stdout
    pd.testing.assert_frame_equal(
        pd.read_csv(tmp_path / FOLD / "history.csv"), pd.read_csv(trained / FOLD / "history.csv")
    )


def test_missing_folds_file_is_one_clear_error(trained, tmp_path):
    shutil.copytree(trained / "data", tmp_path / "data")
    (tmp_path / "data" / "folds" / "folds.parquet").unlink()
    done = finetune(tmp_path)
    assert done.returncode == 2
    assert "folds.parquet: missing" in done.stderr and "Traceback" not in done.stderr


class _StopAfter(L.Callback):
    """Ends training after `epoch` epochs, as a kill right after that epoch's checkpoint would."""

    def __init__(self, epoch: int):
        self.epoch = epoch

    def on_train_epoch_end(self, trainer, module) -> None:
        if len(module.history) == self.epoch:
            trainer.should_stop = True


def test_a_resumed_fold_is_the_fold_it_replaces(smoke_run, tmp_path):
    cfg = validate(
        compose(
            "smoke", [f"paths.data={smoke_run / 'data'}", "augment=all_tile", "model.dropout=0.5"]
        )
    )
    checkpoint = tmp_path / "last.ckpt"

    def fit(stop_after: int | None = None, resume: bool = False) -> FdcModule:
        L.seed_everything(0, verbose=False)
        module = FdcModule(
            vgg16_fdc_of(cfg.model),
            dataclasses.replace(cfg.train, seed=7),
        )
        callbacks = [
            EpochEnd(checkpoint, lambda history: None, {}),
            *([_StopAfter(stop_after)] if stop_after else []),
        ]
        make_trainer(cfg.train, cfg.runtime, 4, callbacks, progress=False).fit(
            module,
            datamodule=datamodule_for(cfg, "all_tile", 0),
            ckpt_path=checkpoint if resume else None,
            weights_only=True,
        )
        return module

    whole = fit()
    checkpoint.unlink()
    assert len(fit(stop_after=2).history) == 2
    resumed = fit(resume=True)
    assert pd.DataFrame(resumed.history).equals(pd.DataFrame(whole.history))
    for key, value in whole.net.state_dict().items():
        assert torch.equal(resumed.net.state_dict()[key], value), key
