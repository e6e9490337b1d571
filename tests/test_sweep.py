"""Hydra multiruns as MLflow sweeps: a parent run, members named and tagged by their swept
values, a failing member marked FAILED while the rest of the sweep goes on, joblib's parallel
members on one SQLite store."""

from __future__ import annotations

import pytest
from conftest import mlflow_runs, run_pipeline_script, tree_hashes

from aerofdc.stages.sweep import run_name


def test_run_names_show_what_a_job_varies_not_where_it_writes():
    overrides = ["augment=all_tile", "cv.fold=0", "paths.data=/tmp/d", "tracking.uri=x", "+a=1"]
    assert run_name("finetune", overrides) == "finetune augment=all_tile cv.fold=0 +a=1"


def by_name(runs: list) -> dict:
    return {r.info.run_name: r for r in runs}


def test_a_failing_member_fails_alone_and_the_sweep_exits_2(tmp_path):
    # stack has no inputs here and 'bad' is no number: both members fail, each with its error
    done = run_pipeline_script(
        "stack",
        "sdi.stride_s=5,bad",
        f"tracking.uri=sqlite:///{tmp_path / 'mlflow.db'}",
        f"hydra.sweep.dir={tmp_path / 'multirun'}",
        cwd=tmp_path,
        multirun=True,
    )
    assert done.returncode == 2, done.stderr
    assert "sweep: 2 of 2 members failed" in done.stderr
    runs = by_name(mlflow_runs(tmp_path))
    parent = runs.pop("sweep stack profile=smoke sdi.stride_s=5,bad")
    assert parent.info.status == "FAILED"
    assert set(runs) == {f"stack profile=smoke sdi.stride_s={v}" for v in ("5", "bad")}
    for member in runs.values():
        assert member.info.status == "FAILED"
        assert member.data.tags["mlflow.parentRunId"] == parent.info.run_id
    assert "missing" in runs["stack profile=smoke sdi.stride_s=5"].data.tags["error"]
    assert "sdi.stride_s" in runs["stack profile=smoke sdi.stride_s=bad"].data.tags["error"]
    assert runs["stack profile=smoke sdi.stride_s=bad"].data.params["sdi.stride_s"] == "bad"


def test_the_slurm_launcher_config_composes_over_submitit(tmp_path):
    done = run_pipeline_script(
        "stack",
        "hydra/launcher=slurm",
        "hydra.launcher.partition=gpu",
        "--cfg=hydra",
        "--package=hydra.launcher",
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert "submitit_launcher.SlurmLauncher" in done.stdout and "partition: gpu" in done.stdout


def test_a_parallel_sweep_nests_its_members_and_their_runs_under_one_parent(swept, evaluated):
    work, done = swept
    assert done.returncode == 2, done.stdout + done.stderr
    assert "sweep: 1 of 3 members failed" in done.stderr
    runs = mlflow_runs(work)
    children: dict[str, list] = {}
    for r in runs:
        children.setdefault(r.data.tags.get("mlflow.parentRunId", ""), []).append(r)
    prefix = "finetune profile=smoke augment=all_tile train.epochs=1"
    (parent,) = [r for r in runs if r.info.run_name == f"sweep {prefix} cv.fold=0,1,7"]
    assert parent.info.status == "FAILED"
    members = by_name(children[parent.info.run_id])
    assert set(members) == {f"{prefix} cv.fold={k}" for k in (0, 1, 7)}
    bad = members[f"{prefix} cv.fold=7"]
    assert bad.info.status == "FAILED" and "cv.fold" in bad.data.tags["error"]
    for k in (0, 1):
        member = members[f"{prefix} cv.fold={k}"]
        assert member.info.status == "FINISHED"
        assert member.data.tags["cv.fold"] == member.data.params["cv.fold"] == str(k)
        # the stage logged into its member run, and its fold run nests under the member
        assert member.data.tags["stage"] == "finetune" and member.data.params["folds"] == str(k)
        (fold,) = children[member.info.run_id]
        assert fold.info.run_name == f"finetune all_tile fold {k}"
        assert fold.info.status == "FINISHED"
        # the member's mean over its one fold: the number the compare view lines members up by
        mean = member.data.metrics["mean_table4_test_acc"]
        assert mean == pytest.approx(fold.data.metrics["table4_test_acc"])
    # each job wrote under its own Hydra directory; the pipeline's models/ and reports/ are as
    # the `evaluated` run left them
    assert (work / "multirun/0/models/finetune/all_tile/fold0/model.pt").is_file()
    for folder in ("models", "reports", "data"):
        assert tree_hashes(work / folder) == tree_hashes(evaluated / folder), folder
