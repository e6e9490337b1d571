"""End to end on the smoke profile: the SDI store, reproducibility, and DVC's caching."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from conftest import copy_repo, dvc, run_pipeline_script, tree_hashes
from omegaconf import OmegaConf

from aerofdc.data.faults import N_CLASSES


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
    one, two = tree_hashes(tmp_path / "data"), tree_hashes(smoke_run / "data")
    assert len(one) > 10 and one == two


@pytest.mark.slow  # runs the whole smoke pipeline under DVC (the fixture), then prune@l1
def test_dvc_repro_caches_and_reruns_only_what_changed(dvc_repo, tmp_path):
    work = copy_repo(dvc_repo, tmp_path / "repo")
    first = (work / "first_repro.log").read_text()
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
    again = dvc(work, "repro")
    assert "Running stage" not in again and "up to date" in again
    shown = dvc(work, "metrics", "show", "--json")
    assert "best_criterion" in shown and "relevance_mass" in shown and "detection_rate" in shown
    # A fold run again (it resumes from its finished last.ckpt; training twice gives the same
    # weights: reliability/test_determinism.py) writes the same bytes, no time or run id, so
    # nothing downstream of it is stale
    forced = dvc(work, "repro", "--force", "--single-item", "finetune@all_repeat-1")
    assert "Running stage 'finetune@all_repeat-1'" in forced
    assert stale(work) == set()

    # What a changed setting makes stale, by DVC's own status: a Grad-CAM setting gradcam
    # alone; prune.lr, which dvc.yaml once missed, the four prune stages alone. Then prune@l1
    # reruns on its own, and what reads its net is stale (evaluate, and generalize and gradcam
    # as dvc.yaml wires them), nothing upstream.
    params = work / "params.yaml"
    original = params.read_text()
    composed = OmegaConf.load(params)
    composed.gradcam.windows_per_class = 1
    params.write_text(OmegaConf.to_yaml(composed))
    assert stale(work) == {"gradcam"}
    composed = OmegaConf.create(original)
    composed.prune.lr = 4e-3
    params.write_text(OmegaConf.to_yaml(composed))
    prunes = {f"prune@{c}" for c in composed.prune.criteria}
    assert stale(work) == prunes
    changed = dvc(work, "repro", "prune@l1")
    assert "Running stage 'prune@l1'" in changed and changed.count("Running stage") == 1
    others = prunes - {"prune@l1"}
    assert {"evaluate", *others} <= stale(work) <= {"evaluate", "gradcam", "generalize", *others}


def stale(work) -> set[str]:
    """`dvc status`: the stages whose dependencies, settings or outputs changed."""
    return set(json.loads(dvc(work, "status", "--json")))


@pytest.mark.slow
def test_a_sweep_leaves_dvc_status_as_it_was(dvc_repo, tmp_path):
    """A multirun writes under its own Hydra directory, never into DVC's outputs, and builds an
    index map the pipeline did not (smoke builds all_tile and all_repeat, not all_flip)."""
    work = copy_repo(dvc_repo, tmp_path / "repo")
    before = dvc(work, "status", "--json")
    sweep = work / "multirun" / "flip"
    done = run_pipeline_script(
        "finetune",
        "augment=all_flip",
        "train.epochs=1",
        "cv.fold=0",
        f"hydra.sweep.dir={sweep}",
        cwd=work,
        multirun=True,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert (sweep / "0/data/augment/all_flip.npy").is_file()
    assert (sweep / "0/models/finetune/all_flip/fold0/model.pt").is_file()
    assert not (work / "models/finetune/all_flip").exists()
    assert dvc(work, "status", "--json") == before
