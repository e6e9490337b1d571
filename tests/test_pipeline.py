"""End to end on the smoke profile: the SDI store, reproducibility, and DVC's caching."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import ROOT, run_pipeline_script, stage_env
from omegaconf import OmegaConf

from aerofdc.config import params_yaml
from aerofdc.data.faults import N_CLASSES


def _hashes(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_sdi_store_has_the_documented_format(smoke_run):
    store = smoke_run / "data" / "sdi"
    sdi, labels = np.load(store / "sdi.npy"), np.load(store / "labels.npy")
    meta = pd.read_parquet(store / "meta.parquet")
    assert sdi.dtype == np.float32 and sdi.shape[1:] == (15, 31)
    assert labels.dtype == np.int64 and len(labels) == len(sdi) == len(meta)
    assert sdi.min() >= 0 and sdi.max() <= 1
    assert np.array_equal(meta.case.to_numpy(), labels)
    assert set(np.unique(labels)) == set(range(N_CLASSES)), "every class on the smoke profile"
    for column in (
        "aircraft",
        "flight",
        "segment",
        "straddles",
        "t_end",
        "fault_col_start",
        "fault_col_end",
        "fully_covered",
    ):
        assert column in meta
    assert set(meta.aircraft) == {"Y", "B1", "B2", "D"}


def test_same_seed_gives_byte_identical_data_with_1_or_2_workers(smoke_run, tmp_path):
    for stage in ("simulate", "inject", "stack", "augment", "folds"):
        extra = ["augment=all"] if stage == "augment" else []
        done = run_pipeline_script(
            stage,
            "simulate.workers=1",
            "paths.data=data",
            "paths.reports=reports",
            *extra,
            cwd=tmp_path,
        )
        assert done.returncode == 0, done.stderr
    one, two = _hashes(tmp_path / "data"), _hashes(smoke_run / "data")
    assert len(one) > 10 and one == two


def _dvc(work: Path, *args: str) -> str:
    # stages call `python`: the one running the tests, as under `uv run`
    env = {**stage_env(), "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    done = subprocess.run(
        [sys.executable, "-m", "dvc", *args],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


@pytest.mark.slow  # runs the whole smoke pipeline under DVC, twice
def test_dvc_repro_caches_and_reruns_only_what_changed(tmp_path):
    work = tmp_path / "repo"
    work.mkdir()
    for item in ("dvc.yaml", "conf", "src", "pipelines", ".dvc/config", ".dvcignore"):
        target = work / item
        target.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree if (ROOT / item).is_dir() else shutil.copy)(ROOT / item, target)
    (work / "params.yaml").write_text(params_yaml("smoke"))
    subprocess.run(["git", "init", "-q"], cwd=work, check=True)

    first = _dvc(work, "repro")
    stages = (
        "simulate",
        "inject",
        "stack",
        "augment@all_tile",
        "folds",
        "finetune@all_repeat-1",
        "compare",
        "prune@taylor",
        "evaluate",
        "gradcam",
        "generalize",
    )
    assert all(f"Running stage '{s}'" in first for s in stages), first
    again = _dvc(work, "repro")
    assert "Running stage" not in again and "up to date" in again
    shown = _dvc(work, "metrics", "show", "--json")
    assert "best_criterion" in shown and "relevance_mass" in shown and "detection_rate" in shown

    # A pruning setting reruns prune and evaluate, never the stages before them.
    params = work / "params.yaml"
    composed = OmegaConf.load(params)
    composed.prune.epochs += 1
    params.write_text(OmegaConf.to_yaml(composed))
    changed = _dvc(work, "repro")
    assert "Running stage 'prune@l1'" in changed and "Running stage 'evaluate'" in changed
    assert "Running stage 'gradcam'" in changed
    for stage in ("simulate", "stack", "folds", "finetune@all_tile-0", "compare"):
        assert f"Running stage '{stage}'" not in changed

    # A Grad-CAM setting reruns gradcam alone.
    composed.gradcam.windows_per_class = 1
    params.write_text(OmegaConf.to_yaml(composed))
    explained = _dvc(work, "repro")
    assert "Running stage 'gradcam'" in explained
    assert (
        "Running stage 'evaluate'" not in explained and "Running stage 'prune@l1'" not in explained
    )
