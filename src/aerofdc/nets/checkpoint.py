"""A fine-tuned fold's resumable checkpoint: the fingerprint of everything that shapes what the
fold learns (its tracked settings, config.tracked, and its input files' contents). A fold
resumes from its `last.ckpt` only when the fingerprint matches; after a change it starts
afresh."""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any

from aerofdc.artifacts import Artifacts
from aerofdc.config import Config, tracked
from aerofdc.io import sha256_file
from aerofdc.nets.train import read_checkpoint_extra

log = logging.getLogger(__name__)


def input_files(cfg: Config, method: str) -> list[Path]:
    """The files a fold trains on: the SDI store, the folds and the method's index map."""
    art = Artifacts.of(cfg)
    return [art.sdi / "sdi.npy", art.sdi / "labels.npy", art.folds, art.index_map(method)]


def training_config(cfg: Config, method: str, fold: int) -> dict[str, Any]:
    """Everything that shapes what a fold learns (logged to MLflow, fingerprinted); runtime-only
    settings (config.RUNTIME) may change on resume."""
    cv = tracked(cfg.cv, leaving_out=("folds", "fold"))
    return {
        "method": method,
        "fold": fold,
        "image_size": cfg.augment.image_size,
        "model": tracked(cfg.model),
        "train": tracked(cfg.train),
        "cv": cv,
    }


def fingerprint(cfg: Config, method: str, fold: int) -> str:
    """A digest of training_config and of every input file's content."""
    h = hashlib.sha256(json.dumps(training_config(cfg, method, fold), sort_keys=True).encode())
    for path in input_files(cfg, method):
        h.update(sha256_file(path).encode() if path.is_file() else b"missing")
    return h.hexdigest()


def resumable(checkpoint: Path, expected: str, chief: bool) -> dict[str, Any] | None:
    """The extra state of `checkpoint` when its fingerprint is `expected`; else None, and the
    stale file removed (by rank 0, `chief`)."""
    if not checkpoint.is_file():
        return None
    extra = read_checkpoint_extra(checkpoint)
    if extra and extra.get("fingerprint") == expected:
        return extra
    if chief:  # every DDP rank comes to the same answer; rank 0 says it and removes the file
        log.info(f"{checkpoint}: made with another config or data; this fold starts afresh")
        checkpoint.unlink(missing_ok=True)
    return None
