"""Kills at the named fault points (aerofdc.killpoints: AEROFDC_KILL_AT) and what a rerun makes
of them: the atomic write leaves the old file or folder and its leftovers go on the next write;
an MLflow run of a killed stage is marked FAILED when the stage runs again (only its own, dead
runs); an Optuna trial killed between its end and its record is failed at once on the rerun,
and the trials that finished are not trained again; a fold killed mid-epoch resumes to the
weights and history of an uninterrupted run."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import optuna
import pandas as pd
import pytest
import torch
from conftest import copy_run, mlflow_runs, run_pipeline_script, stage_env
from mlflow.tracking import MlflowClient

from aerofdc import killpoints, tracking
from aerofdc.config import compose
from aerofdc.io import atomic_dir, write_text
from aerofdc.nets.modelfile import load_model_file

KILLED = -signal.SIGKILL


def killed_at(point: str, code: str, cwd: Path) -> subprocess.CompletedProcess:
    """`code` run by a fresh Python in `cwd` with AEROFDC_KILL_AT=`point`."""
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env={**stage_env(), killpoints.ENV: point},
    )


def test_every_point_is_named_in_one_place():
    import aerofdc

    src = Path(aerofdc.__file__).parent
    calls = {p: 0 for p in killpoints.POINTS}
    for module in src.rglob("*.py"):
        for point in killpoints.POINTS:
            calls[point] += module.read_text().count(f'reached("{point}")')
    assert all(n >= 1 for n in calls.values()), calls


def test_a_write_killed_before_its_rename_leaves_the_old_file_and_its_leftover_goes(tmp_path):
    target = tmp_path / "summary.json"
    target.write_text("old\n")
    done = killed_at(
        "atomic_write",
        f"from aerofdc.io import write_text; write_text({str(target)!r}, 'new\\n')",
        tmp_path,
    )
    assert done.returncode == KILLED, done.stderr
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.glob(".summary.json.*.tmp")]  # the killed write's
    write_text(target, "newer\n")
    assert target.read_text() == "newer\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_a_folder_swap_killed_before_its_renames_leaves_the_old_folder(tmp_path):
    folder = tmp_path / "pruned"
    folder.mkdir()
    (folder / "fold0.pt").write_bytes(b"old")
    done = killed_at(
        "atomic_write",
        f"""
        from pathlib import Path
        from aerofdc.io import atomic_dir
        with atomic_dir({str(folder)!r}) as out:
            (Path(out) / "fold0.pt").write_bytes(b"new")
        """,
        tmp_path,
    )
    assert done.returncode == KILLED, done.stderr
    assert (folder / "fold0.pt").read_bytes() == b"old"
    with atomic_dir(folder) as out:
        (out / "fold0.pt").write_bytes(b"newer")
    assert (folder / "fold0.pt").read_bytes() == b"newer"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pruned"]


def test_the_runs_of_a_killed_stage_are_failed_when_it_runs_again_and_no_other(tmp_path):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    done = killed_at(
        "mlflow_run",
        f"""
        from aerofdc import tracking
        tracking.setup({uri!r}, "aerofdc")
        with tracking.stage_run("prune l1", {{}}):
            pass
        """,
        tmp_path,
    )
    assert done.returncode == KILLED, done.stderr
    client = MlflowClient(tracking_uri=uri)
    found = client.get_experiment_by_name("aerofdc")
    assert found is not None
    experiment = found.experiment_id
    (dead,) = client.search_runs([experiment])
    assert dead.info.status == "RUNNING"
    # a run of this live process and one of another machine, both RUNNING
    owner = {"stage": "prune", tracking.HOST_TAG: dead.data.tags[tracking.HOST_TAG]}
    live = client.create_run(experiment, tags={**owner, tracking.PID_TAG: str(os.getpid())})
    elsewhere = client.create_run(
        experiment, tags={**owner, tracking.HOST_TAG: "another-host", tracking.PID_TAG: "1"}
    )
    other_stage = client.create_run(
        experiment, tags={**owner, "stage": "evaluate", tracking.PID_TAG: "999999999"}
    )
    tracking.setup(uri, "aerofdc")
    with tracking.stage_run("prune l1", {}):
        pass
    status = {r.info.run_id: r.info.status for r in client.search_runs([experiment])}
    assert status[dead.info.run_id] == "FAILED"
    assert status[live.info.run_id] == "RUNNING" and status[elsewhere.info.run_id] == "RUNNING"
    assert status[other_stage.info.run_id] == "RUNNING"  # another stage's: its own rerun's
    assert sorted(status.values()).count("FINISHED") == 1  # the rerun's own


@pytest.mark.slow
def test_a_trial_killed_before_its_record_is_failed_and_finished_trials_are_not_trained_again(
    smoke_trained, tmp_path
):
    work = copy_run(smoke_trained, tmp_path / "work")
    study_overrides = ["prune=taylor", "tune.trials=3", "tune.objective=accuracy"]
    done = run_pipeline_script(
        "prune", *study_overrides, cwd=work, env={killpoints.ENV: "trial_end:2"}
    )
    assert done.returncode == KILLED, done.stdout + done.stderr
    (study,) = optuna.get_all_study_summaries(f"sqlite:///{work / 'optuna.db'}")
    loaded = optuna.load_study(
        study_name=study.study_name, storage=f"sqlite:///{work / 'optuna.db'}"
    )
    states = [t.state for t in loaded.trials]
    assert states == [optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.RUNNING]
    done = run_pipeline_script("prune", *study_overrides, cwd=work)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "was killed; marked failed" in done.stdout + done.stderr
    loaded = optuna.load_study(
        study_name=study.study_name, storage=f"sqlite:///{work / 'optuna.db'}"
    )
    states = [t.state for t in loaded.trials]
    assert states.count(optuna.trial.TrialState.COMPLETE) == 3
    assert states[1] == optuna.trial.TrialState.FAIL
    # trial 0 trained once, in the killed run; the killed run's MLflow runs are FAILED
    names = [r.data.tags.get("mlflow.runName") for r in mlflow_runs(work, "tags.stage = 'prune'")]
    assert names.count("tune taylor trial 0") == 1
    killed = [r for r in mlflow_runs(work, "tags.stage = 'prune'") if r.info.status == "RUNNING"]
    assert not killed


@pytest.mark.slow
def test_a_fold_killed_mid_epoch_resumes_to_the_uninterrupted_weights(smoke_run, tmp_path):
    overrides = ["augment=all_tile", "cv.fold=0", "train.epochs=3"]
    fold = Path("models/finetune/all_tile/fold0")

    def fresh(name: str) -> Path:
        work = tmp_path / name
        (work / "data").mkdir(parents=True)
        for part in ("sdi", "augment", "folds"):
            os.symlink(smoke_run / "data" / part, work / "data" / part)
        return work

    whole = fresh("whole")
    done = run_pipeline_script("finetune", *overrides, cwd=whole)
    assert done.returncode == 0, done.stdout + done.stderr
    summary = json.loads((whole / fold / "summary.json").read_text())
    t = compose("smoke").train
    batches = math.ceil(summary["train_windows"] / t.batch_size)
    if t.limit_batches is not None:
        batches = min(batches, t.limit_batches)
    killed = fresh("killed")
    mid_second_epoch = f"mid_epoch:{batches + batches // 2 + 1}"
    done = run_pipeline_script(
        "finetune", *overrides, cwd=killed, env={killpoints.ENV: mid_second_epoch}
    )
    assert done.returncode == KILLED, done.stdout + done.stderr
    assert not (killed / fold / "model.pt").exists()
    assert len(pd.read_csv(killed / fold / "history.csv")) == 1  # epoch 1's checkpoint
    done = run_pipeline_script("finetune", *overrides, cwd=killed)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "resuming from" in done.stdout
    pd.testing.assert_frame_equal(
        pd.read_csv(whole / fold / "history.csv"), pd.read_csv(killed / fold / "history.csv")
    )
    net, _ = load_model_file(whole / fold / "model.pt")
    resumed, _ = load_model_file(killed / fold / "model.pt")
    a, b = net.state_dict(), resumed.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
