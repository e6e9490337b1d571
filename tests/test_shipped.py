"""The trained default the package ships (aerofdc.deploy.shipped) is the net evaluate registered
at this commit, and `aerofdc detect LOG` uses it where no project's registered net is at hand."""

from __future__ import annotations

import json
import subprocess

import pytest
from conftest import AEROFDC, ROOT, stage_env
from test_detect import flight_table

from aerofdc.deploy.shipped import MODEL, PROVENANCE, locked_output, md5_file
from aerofdc.io import sha256_file
from aerofdc.logs.flightlog import write_log
from aerofdc.nets.modelfile import load_model_file


def test_the_shipped_net_is_the_registered_net_of_this_commit():
    provenance = json.loads(PROVENANCE.read_text())
    assert sha256_file(MODEL) == provenance["sha256"] and md5_file(MODEL) == provenance["md5"]
    best = json.loads((ROOT / "reports" / "best_model.json").read_text())
    assert (provenance["source"], provenance["registered"]) == (best["pruned"], best["uri"])
    # the pipeline output that holds it, as dvc.lock has it now: a rerun that changed the net
    # changed this hash, and `make ship` must be run again
    assert locked_output(ROOT / "dvc.lock", best["pruned"]) == provenance["dvc_lock"]
    _, meta = load_model_file(MODEL)
    assert meta.persistence and meta.fold == 0 and MODEL.stat().st_size < 1_000_000
    # the DVC cache's list of that output's files, where this checkout has it, names its md5
    digest = provenance["dvc_lock"]["md5"].removesuffix(".dir")
    manifest = ROOT / ".dvc" / "cache" / "files" / "md5" / digest[:2] / f"{digest[2:]}.dir"
    if manifest.is_file():
        inside = best["pruned"].removeprefix(provenance["dvc_lock"]["path"] + "/")
        files = {entry["relpath"]: entry["md5"] for entry in json.loads(manifest.read_text())}
        assert files[inside] == provenance["md5"]


@pytest.mark.slow  # a process that imports torch
def test_detect_without_a_model_outside_a_project_uses_the_shipped_net(tmp_path):
    log = tmp_path / "flight.csv"
    write_log(flight_table(seconds=90.0), log)

    def detect(*args: str) -> str:
        done = subprocess.run(
            [str(AEROFDC), "detect", str(log), *args],
            cwd=tmp_path,  # no reports/best_model.json here
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
            env=stage_env(),
        )
        assert done.returncode == 0, done.stderr
        return done.stdout

    out = detect()
    assert f"with {MODEL}:" in out
    shipped = (tmp_path / "flight.pred.csv").read_bytes()
    detect("--model", str(MODEL), "--out", str(tmp_path / "explicit.csv"))
    assert (tmp_path / "explicit.csv").read_bytes() == shipped
