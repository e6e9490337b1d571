"""A multirun job's workspace: its inputs linked from the pipeline's paths, what it writes
kept in its own folder, a missing index map built there."""

from __future__ import annotations

import numpy as np
from omegaconf import OmegaConf

from aerofdc.config import Config, compose, validate
from aerofdc.data.augment import index_map
from aerofdc.stages.workspace import link_inputs, stage_inputs


def _pipeline(tmp_path):
    """A fake pipeline's data/ and models/ with what finetune reads."""
    (tmp_path / "data/sdi").mkdir(parents=True)
    (tmp_path / "data/sdi/sdi.npy").write_bytes(b"sdi")
    (tmp_path / "data/folds").mkdir()
    (tmp_path / "data/folds/folds.parquet").write_bytes(b"folds")
    (tmp_path / "data/augment").mkdir()
    np.save(tmp_path / "data/augment/all_tile.npy", index_map("all_tile", 32))
    raw = compose("smoke", ["augment=all_flip"])
    raw.paths = OmegaConf.create({k: str(tmp_path / k) for k in ("data", "models", "reports")})
    return raw


def test_finetune_inputs_are_its_dvc_data_dependencies():
    assert set(stage_inputs("finetune")) == {
        "data/sdi",
        "data/folds",
        "data/augment/${item.method}.npy",
    }
    assert stage_inputs("no such stage") == []


def test_a_job_links_its_inputs_and_builds_a_missing_index_map(tmp_path):
    raw = _pipeline(tmp_path / "pipeline")
    job = tmp_path / "multirun/0"
    link_inputs(raw, "finetune", job)
    assert (job / "data/sdi").is_dir() and not (job / "data/sdi").is_symlink()
    assert (job / "data/sdi/sdi.npy").read_bytes() == b"sdi"
    assert (job / "data/augment/all_tile.npy").is_symlink()
    built = job / "data/augment/all_flip.npy"  # all_flip: configured, not built by the pipeline
    assert not built.is_symlink() and np.array_equal(np.load(built), index_map("all_flip", 32))
    assert not (tmp_path / "pipeline/data/augment/all_flip.npy").exists()
    # writing beside an input stays in the job's folder
    (job / "data/sdi/extra.npy").write_bytes(b"x")
    assert not (tmp_path / "pipeline/data/sdi/extra.npy").exists()
    link_inputs(raw, "finetune", job)  # a second task of the same job: nothing to redo


def test_a_job_config_moves_every_path_under_its_folder(tmp_path):
    cfg: Config = validate(compose("smoke")).under(tmp_path)
    assert (cfg.paths.data, cfg.paths.models, cfg.paths.reports) == tuple(
        str(tmp_path / k) for k in ("data", "models", "reports")
    )


def test_a_job_builds_its_index_map_where_the_pipeline_has_no_data(tmp_path):
    raw = compose("smoke", ["augment=all_tile"])
    raw.paths = OmegaConf.create({k: str(tmp_path / k) for k in ("data", "models", "reports")})
    link_inputs(raw, "finetune", tmp_path / "job")
    assert (tmp_path / "job/data/augment/all_tile.npy").is_file()
