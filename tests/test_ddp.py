"""Fine-tuning past one process: Lightning's DDP on two CPU processes (gloo), and the pieces
that make it correct (each rank's share of the data, rank 0 alone writing and logging)."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pandas as pd
import pytest
import torch
from conftest import mlflow_runs, run_pipeline_script
from lightning.fabric.utilities import rank_zero as fabric_rank_zero
from lightning.pytorch.utilities import rank_zero
from lightning_utilities.core import rank_zero as utils_rank_zero

from aerofdc.config import ConfigError, Train
from aerofdc.data.datamodule import EpochShuffle
from aerofdc.data.faults import N_CLASSES
from aerofdc.nets import train
from aerofdc.nets.modelfile import load_model_file
from aerofdc.nets.train import ddp_rank

FOLD = Path("models/finetune/all_tile/fold0")
DDP = ["train.accelerator=cpu", "train.strategy=ddp", "train.devices=2"]


def test_ranks_share_each_epochs_shuffle_evenly():
    one = list(EpochShuffle(11, seed=3))
    assert sorted(one) == list(range(11))
    shares = [list(EpochShuffle(11, seed=3, rank=r, world=2)) for r in (0, 1)]
    assert [len(s) for s in shares] == [6, 6]  # the same steps on both ranks: one window twice
    assert sorted(shares[0] + shares[1]) == sorted([*range(11), one[0]])
    assert shares[0] == one[::2] and shares[1] == [*one[1::2], one[0]]


def test_a_lone_process_is_rank_0_and_a_multirun_cannot_launch_ranks(monkeypatch):
    # building a DDP Trainer sets Lightning's process-wide rank: put it back afterwards
    for module in (rank_zero, fabric_rank_zero, utils_rank_zero):
        monkeypatch.setattr(
            module.rank_zero_only, "rank", getattr(module.rank_zero_only, "rank", 0)
        )
    assert ddp_rank(Train(accelerator="cpu")) == 0
    ddp = Train(accelerator="cpu", strategy="ddp", devices=2)
    assert ddp_rank(ddp) == 0  # the launcher, before it starts rank 1
    monkeypatch.setenv("LOCAL_RANK", "1")
    assert ddp_rank(ddp) == 1  # what Lightning's launcher starts
    monkeypatch.delenv("LOCAL_RANK")
    monkeypatch.setattr(train, "_in_hydra_multirun", lambda: True)  # a job of `-m`: run below
    assert ddp_rank(Train(accelerator="cpu")) == 0  # one process launches nothing
    with pytest.raises(ConfigError, match="^train.strategy: .*multirun"):
        ddp_rank(ddp)


def test_a_later_slurm_task_of_a_sweep_member_opens_no_member_run(tmp_path, monkeypatch):
    # submitit runs a member in each of its SLURM tasks: task 1's must not be a second member
    monkeypatch.setenv("SLURM_PROCID", "1")
    run_pipeline_script(
        "stack",
        "sdi.stride_s=5",
        f"tracking.uri=sqlite:///{tmp_path / 'mlflow.db'}",
        f"hydra.sweep.dir={tmp_path / 'multirun'}",
        cwd=tmp_path,
        multirun=True,
    )
    assert [r.info.run_name for r in mlflow_runs(tmp_path)] == [
        "sweep stack profile=smoke sdi.stride_s=5"
    ]


def test_ddp_on_two_processes_trains_a_fold_beside_one_process(smoke_trained, tmp_path):
    """2-process DDP (gloo) on the smoke profile, to the end; its accuracy beside the same fold
    trained in one process (smoke_trained). They cannot be equal: the ranks' shares, the global
    batch (2 x train.batch_size) and the batch-norm statistics differ."""
    work = tmp_path
    shutil.copytree(smoke_trained / "data", work / "data")
    started = time.perf_counter()
    done = run_pipeline_script("finetune", "augment=all_tile", "cv.fold=0", *DDP, cwd=work)
    seconds = time.perf_counter() - started
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.count("finetune: all_tile fold 0: Table 4 test acc") == 1  # rank 0's line
    runs = mlflow_runs(work)
    assert len(runs) == 2 and {r.info.status for r in runs} == {"FINISHED"}  # stage + fold
    (fold_run,) = [r for r in runs if r.data.tags.get("method") == "all_tile"]
    assert fold_run.data.params["train.strategy"] == "ddp"
    assert fold_run.data.params["train.devices"] == "2"
    model, meta = load_model_file(work / FOLD / "model.pt")
    with torch.no_grad():
        assert model(torch.zeros(2, 1, meta.image_size, meta.image_size)).shape == (2, N_CLASSES)
    ddp = json.loads((work / FOLD / "summary.json").read_text())
    one = json.loads((smoke_trained / FOLD / "summary.json").read_text())
    history = pd.read_csv(work / FOLD / "history.csv")
    assert list(history.epoch) == [1, 2, 3]
    assert fold_run.data.metrics["last_test_acc"] == pytest.approx(ddp["test_acc"])
    for summary in (ddp, one):
        assert 0 <= summary["test_acc"] <= 1 and 0 <= summary["table4_test_acc"] <= 1
        # every test and validation window scored once: a count of windows right, not padded
        for part in ("test", "val"):
            right = summary[f"{part}_acc"] * summary[f"{part}_windows"]
            assert right == pytest.approx(round(right), abs=1e-4), part
    one_loss = pd.read_csv(smoke_trained / FOLD / "history.csv").train_loss.iloc[-1]
    print(
        f"\nall_tile fold 0, smoke profile: 2-process DDP test acc {ddp['test_acc']:.3f} "
        f"(Table 4 {ddp['table4_test_acc']:.3f}, last train loss {history.train_loss.iloc[-1]:.3f}"
        f"; {seconds:.0f} s for the stage), one process test acc {one['test_acc']:.3f} (Table 4 "
        f"{one['table4_test_acc']:.3f}, last train loss {one_loss:.3f}); "
        f"{ddp['test_windows']} test windows, majority class {ddp['test_majority_rate']:.3f}"
    )
