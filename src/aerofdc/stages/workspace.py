"""A Hydra multirun job's own workspace, so that a sweep never writes into what DVC tracks.

A job of `python pipelines/STAGE.py -m ...` runs with its `paths` moved under its Hydra output
directory (multirun/DATE/TIME/N/{data,models,reports}). Its inputs are linked there from the
pipeline's paths: exactly the `data/`, `models/` and `reports/` dependencies dvc.yaml lists
for STAGE, a file as a link, a folder as a folder of links to its entries (a templated one,
such as `data/augment/${item.method}.npy`, as its folder), so the job reads what `dvc repro`
made and whatever it writes, even beside an input, lands in its own folder.
An index map a job needs but the pipeline did not build (the cpu profile builds two of the
seven methods) is built there: it is a pure function of the method and the image size.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import yaml
from omegaconf import DictConfig, OmegaConf

from aerofdc.artifacts import Artifacts
from aerofdc.config import CONF_DIR
from aerofdc.data.augment import METHODS, index_map
from aerofdc.io import write_array

DVC_YAML = CONF_DIR.parent / "dvc.yaml"
ROOTS = ("data", "models", "reports")  # dvc.yaml's first path components: config.Paths' fields


def stage_inputs(stage: str) -> list[str]:
    """dvc.yaml's data/, models/ and reports/ dependencies of `stage` (none if it is not one)."""
    stages = yaml.safe_load(DVC_YAML.read_text())["stages"]
    body = stages.get(stage, {})
    deps = body.get("do", body).get("deps", [])
    return [d for d in deps if d.split("/", 1)[0] in ROOTS]


def _link(source: Path, target: Path) -> None:
    """`target` -> `source`; a folder becomes a real folder of links to its entries. Every task
    of a multi-task job (SLURM DDP) links the same, so a link another made is fine."""
    if not source.exists():
        return
    pairs = [(source, target)]
    if source.is_dir():
        target.mkdir(parents=True, exist_ok=True)
        pairs = [(entry, target / entry.name) for entry in sorted(source.iterdir())]
    for src, dst in pairs:
        dst.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileExistsError):
            dst.symlink_to(src.resolve(), target_is_directory=src.is_dir())


def link_inputs(raw: DictConfig, stage: str, job_dir: Path) -> None:
    """Link `stage`'s inputs from the composed config's paths into `job_dir` (Config.under's
    layout), and build the index maps of its augment.methods that are not there."""
    roots = {
        name: Path(str(OmegaConf.select(raw, f"paths.{name}", default=name))) for name in ROOTS
    }
    inputs = stage_inputs(stage)
    for dep in inputs:
        root, rest = dep.split("/", 1)
        source, target = roots[root] / rest, job_dir / root / rest
        if "${" in rest:  # a foreach / matrix item's file: its folder
            source, target = source.parent, target.parent
        _link(source, target)
    if not any(d.startswith("data/augment") for d in inputs):
        return
    size = OmegaConf.select(raw, "augment.image_size")
    art = Artifacts(job_dir / "data", job_dir / "models", job_dir / "reports")
    for method in OmegaConf.select(raw, "augment.methods", default=[]):
        if method in METHODS and isinstance(size, int) and not art.index_map(method).exists():
            art.index_maps.mkdir(parents=True, exist_ok=True)  # also where the pipeline has none
            write_array(index_map(method, size), art.index_map(method))
