"""dvc.yaml's params cannot drift from the code: each stage lists exactly the settings its run
reads (recorded while the smoke pipeline runs under DVC, config.recorded_reads), leaving out
the runtime-only ones (config.RUNTIME) and those its command line sets for a foreach item."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml
from conftest import ROOT

from aerofdc.config import schema_leaves

LEAVES = schema_leaves()  # dotted key -> runtime-only


def _stages() -> dict[str, dict]:
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    return {name: stage.get("do", stage) for name, stage in stages.items()}


def covered(key: str) -> set[str]:
    """The settings a dvc.yaml param stands for: itself, or every setting of its section."""
    return {leaf for leaf in LEAVES if leaf == key or leaf.startswith(key + ".")}


def set_by_command(cmd: str) -> set[str]:
    """Keys a stage's command overrides (`'augment.methods=[${item}]' cv.fold=${item.fold}`):
    DVC's foreach / matrix tracks those, not its params."""
    return set(re.findall(r"([a-z_]+\.[a-z_.]+)=", cmd))


def stage_reads(folder: Path) -> dict[str, set[str]]:
    reads: dict[str, set[str]] = {}
    for path in folder.glob("*.json"):
        stage = path.stem.rsplit("-", 1)[0]
        reads.setdefault(stage, set()).update(json.loads(path.read_text()))
    return reads


@pytest.mark.parametrize("stage", sorted(_stages()))
def test_each_stage_lists_exactly_the_settings_it_reads(dvc_repo, stage):
    body = _stages()[stage]
    read = stage_reads(dvc_repo / "reads").get(stage)
    assert read, f"{stage}: no reads recorded (did it run under DVC?)"
    skipped = set_by_command(body["cmd"])
    wanted = {k for k in read if not LEAVES.get(k, False) and k not in skipped}
    listed = set().union(*(covered(p) for p in body.get("params", [])))
    runtime = sorted(k for k in listed if LEAVES[k])
    assert not runtime, f"{stage}: dvc.yaml params track runtime-only settings {runtime}"
    assert not (missing := sorted(wanted - listed)), f"{stage}: read, not in params: {missing}"
    assert not (unread := sorted(listed - wanted)), f"{stage}: in params, never read: {unread}"


def test_every_setting_of_a_stage_is_a_schema_setting(dvc_repo):
    unknown = {k for keys in stage_reads(dvc_repo / "reads").values() for k in keys} - set(LEAVES)
    assert not unknown
