"""The trained default that ships inside the package: the cpu profile's registered pruned net
(under 1 MB), so that `aerofdc detect LOG` works right after install, with no `make run`.

`make ship` copies the net evaluate registered (reports/best_model.json names its file) to
aerofdc/deploy/default/model.pt and writes beside it `provenance.json`: the file's sha256 and
md5, where it came from, and the hash dvc.lock records for the stage output that holds it.
tests/test_shipped.py holds the shipped file to those, and those to the committed dvc.lock and
best_model.json: when a rerun of the pipeline changes the registered net, the test fails until
`make ship` is run again and its files committed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
from pathlib import Path
from typing import Any

import yaml

from aerofdc import progress
from aerofdc.artifacts import Artifacts
from aerofdc.errors import InputError
from aerofdc.io import atomic_file, sha256_file, write_text

log = logging.getLogger("aerofdc.deploy.shipped")  # not __name__: as `python -m` it is __main__

FOLDER = Path(__file__).parent / "default"
MODEL = FOLDER / "model.pt"
PROVENANCE = FOLDER / "provenance.json"


def shipped_model() -> Path | None:
    """The model file the package ships, where this install has one."""
    return MODEL if MODEL.is_file() else None


def md5_file(path: Path) -> str:
    """The md5 DVC names a file by."""
    return hashlib.md5(path.read_bytes(), usedforsecurity=False).hexdigest()


def locked_output(lock: Path, source: str) -> dict[str, str]:
    """The stage and output of `lock` (dvc.lock) that hold the file `source`, with its hash."""
    stages = yaml.safe_load(lock.read_text())["stages"]
    for stage, entry in stages.items():
        for out in entry.get("outs", []):
            if source == out["path"] or source.startswith(out["path"].rstrip("/") + "/"):
                return {"stage": stage, "path": out["path"], "md5": out["md5"]}
    raise InputError(f"{lock}: no stage output holds {source}")


def ship(art: Artifacts, lock: Path = Path("dvc.lock"), folder: Path = FOLDER) -> dict[str, Any]:
    """Copy the registered net into `folder` with its provenance; the provenance."""
    if not art.best_model.is_file():
        raise InputError(f"{art.best_model}: missing; run the pipeline (make run) first")
    best = json.loads(art.best_model.read_text())
    source = Path(best["pruned"])
    if not source.is_file():
        raise InputError(f"{source}: missing (named by {art.best_model}); run the pipeline first")
    provenance = {
        "source": str(source),
        "criterion": best["criterion"],
        "net": best["net"],
        "registered": best["uri"],
        "sha256": sha256_file(source),
        "md5": md5_file(source),
        "bytes": source.stat().st_size,
        "dvc_lock": locked_output(lock, str(source)),
    }
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_file(folder / MODEL.name) as tmp:
        shutil.copyfile(source, tmp)
    write_text(folder / PROVENANCE.name, json.dumps(provenance, indent=2) + "\n")
    return provenance


def main() -> int:
    def body() -> None:
        provenance = ship(Artifacts.default())
        log.info(
            f"{provenance['source']} ({provenance['bytes']:,} bytes, {provenance['criterion']} "
            f"{provenance['net']} net) -> {MODEL}; commit it with {PROVENANCE.name}"
        )

    return progress.command("ship", body)


if __name__ == "__main__":
    raise SystemExit(main())
