"""Fine-tuning past one process: Lightning's DDP on two CPU processes (gloo), and the pieces
that make it correct (each rank's share of the data, rank 0 alone writing and logging)."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import pandas as pd
import pytest
import torch
from conftest import mlflow_runs, run_pipeline_script
from lightning.fabric.utilities import rank_zero as fabric_rank_zero
from lightning.pytorch.utilities import rank_zero
from lightning_utilities.core import rank_zero as utils_rank_zero
from test_learning import EPOCHS, MIN_TEST_ACC, synthetic_store

from aerofdc.config import compose, validate
from aerofdc.data.datamodule import EpochShuffle
from aerofdc.data.faults import N_CLASSES
from aerofdc.nets.modelfile import load_model_file
from aerofdc.nets.train import ddp_rank

FOLD = Path("models/finetune/all_tile/fold0")
DDP = ["runtime.accelerator=cpu", "train.strategy=ddp", "train.devices=2"]
# |DDP - one process| test accuracy on the synthetic task: 8 of its 160 test windows (measured
# 0.000: both 1.000); each must also reach test_learning's MIN_TEST_ACC (a one-class net: 0.100)
DDP_TOLERANCE = 0.05


def test_ranks_share_each_epochs_shuffle_evenly():
    one = list(EpochShuffle(11, seed=3))
    assert sorted(one) == list(range(11))
    shares = [list(EpochShuffle(11, seed=3, rank=r, world=2)) for r in (0, 1)]
    assert [len(s) for s in shares] == [6, 6]  # the same steps on both ranks: one window twice
    assert sorted(shares[0] + shares[1]) == sorted([*range(11), one[0]])
    assert shares[0] == one[::2] and shares[1] == [*one[1::2], one[0]]


def test_a_lone_process_is_rank_0_and_a_launched_rank_its_own(monkeypatch):
    # building a DDP Trainer sets Lightning's process-wide rank: put it back afterwards
    for module in (rank_zero, fabric_rank_zero, utils_rank_zero):
        monkeypatch.setattr(
            module.rank_zero_only, "rank", getattr(module.rank_zero_only, "rank", 0)
        )
    cfg = validate(compose("smoke"))
    lone, cpu = cfg.train, dataclasses.replace(cfg.runtime, accelerator="cpu")
    assert ddp_rank(lone, cpu) == 0
    ddp = dataclasses.replace(lone, strategy="ddp", devices=2)
    assert ddp_rank(ddp, cpu) == 0  # the launcher, before it starts rank 1
    monkeypatch.setenv("LOCAL_RANK", "1")
    assert ddp_rank(ddp, cpu) == 1  # what Lightning's launcher starts


# joblib's workers (parallel) are what a check of '-m' in sys.argv missed; the slower of the two
@pytest.mark.parametrize("launcher", ["basic", pytest.param("parallel", marks=pytest.mark.slow)])
def test_a_ddp_job_of_a_multirun_fails_with_one_line_and_the_sweep_exits_2(tmp_path, launcher):
    # the real refusal: pipelines/finetune.py -m, with Hydra's in-process launcher and with
    # joblib's workers (whose command line carries no -m); it refuses before reading any data
    done = run_pipeline_script(
        "finetune",
        f"hydra/launcher={launcher}",
        "augment=all_tile",
        "cv.fold=0",
        *DDP,
        f"tracking.uri=sqlite:///{tmp_path / 'mlflow.db'}",
        f"hydra.sweep.dir={tmp_path / 'multirun'}",
        cwd=tmp_path,
        multirun=True,
    )
    assert done.returncode == 2, done.stdout + done.stderr
    refusal = "train.strategy: ddp on 2 processes in a Hydra multirun: "
    (line,) = [x for x in done.stderr.splitlines() if x.startswith("finetune: error: ")]
    assert line.startswith(f"finetune: error: {refusal}") and "Traceback" not in done.stderr
    assert "sweep: 1 of 1 members failed" in done.stderr
    (member,) = [r for r in mlflow_runs(tmp_path) if r.data.tags.get("sweep_member") == "true"]
    assert member.info.status == "FAILED" and member.data.tags["error"].startswith(refusal)
    assert "\n" not in member.data.tags["error"]
    assert not (tmp_path / "models").exists() and not list(tmp_path.rglob("*.ckpt"))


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


@pytest.mark.slow
def test_ddp_on_two_processes_learns_what_one_process_learns(tmp_path):
    """2-process DDP (gloo) and one process, each through the finetune stage to the end, on the
    synthetic separable task of tests/test_learning.py (the smoke pipeline's nets answer one
    class however they are trained, so its data cannot tell a working DDP from a broken one).
    They cannot be equal: the ranks' shares, the global batch (2 x train.batch_size, so half
    the steps) and the batch-norm statistics differ."""
    summaries, seconds = {}, {}
    for name, extra in (("one", ["runtime.accelerator=cpu"]), ("ddp", DDP)):
        work = tmp_path / name
        synthetic_store(work / "data")
        started = time.perf_counter()
        done = run_pipeline_script(
            "finetune",
            "augment=all_tile",
            "cv.fold=0",
            f"train.epochs={EPOCHS}",
            "runtime.threads=1",
            *extra,
            cwd=work,
        )
        seconds[name] = time.perf_counter() - started
        assert done.returncode == 0, done.stdout + done.stderr
        assert done.stdout.count("finetune: all_tile fold 0: Table 4 test acc") == 1  # rank 0's
        summaries[name] = json.loads((work / FOLD / "summary.json").read_text())
    work = tmp_path / "ddp"
    runs = mlflow_runs(work)
    assert len(runs) == 2 and {r.info.status for r in runs} == {"FINISHED"}  # stage + fold
    (fold_run,) = [r for r in runs if r.data.tags.get("method") == "all_tile"]
    assert fold_run.data.params["train.strategy"] == "ddp"
    assert fold_run.data.params["train.devices"] == "2"
    model, meta = load_model_file(work / FOLD / "model.pt")
    with torch.no_grad():
        assert model(torch.zeros(2, 1, meta.image_size, meta.image_size)).shape == (2, N_CLASSES)
    ddp, one = summaries["ddp"], summaries["one"]
    history = pd.read_csv(work / FOLD / "history.csv")
    assert list(history.epoch) == list(range(1, EPOCHS + 1))
    assert fold_run.data.metrics["last_test_acc"] == pytest.approx(ddp["test_acc"])
    # every test and validation window scored once: a count of windows right, not padded
    for part in ("test", "val"):
        assert ddp[f"{part}_windows"] == one[f"{part}_windows"]
        right = ddp[f"{part}_acc"] * ddp[f"{part}_windows"]
        assert right == pytest.approx(round(right), abs=1e-4), part
    print(
        f"\nsynthetic task, all_tile fold 0, {EPOCHS} epochs: 2-process DDP test acc "
        f"{ddp['test_acc']:.3f} (last train loss {history.train_loss.iloc[-1]:.3f}; "
        f"{seconds['ddp']:.0f} s for the stage), one process {one['test_acc']:.3f} "
        f"({seconds['one']:.0f} s); {ddp['test_windows']} test windows, majority class "
        f"{ddp['test_majority_rate']:.3f}"
    )
    for name, summary in summaries.items():
        assert summary["test_acc"] >= MIN_TEST_ACC, (
            f"{name}: test acc {summary['test_acc']:.3f} on a separable task (majority class "
            f"{summary['test_majority_rate']:.3f}); it must reach {MIN_TEST_ACC}"
        )
    assert abs(ddp["test_acc"] - one["test_acc"]) <= DDP_TOLERANCE, (
        f"DDP test acc {ddp['test_acc']:.3f}, one process {one['test_acc']:.3f}: more than "
        f"{DDP_TOLERANCE} apart"
    )
