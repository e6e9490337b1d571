"""Writing outputs so that a killed stage never leaves a half-written file for DVC: the one
home of atomic writes (a temporary name beside the target, then a rename)."""

from __future__ import annotations

import contextlib
import glob
import hashlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from aerofdc.killpoints import reached


def _beside(path: Path) -> Path:
    # per process: two processes writing one target never share a temporary file
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def process_alive(pid: int) -> bool:
    """Whether process `pid` runs on this machine (a temporary file or a run of a process on
    another machine sharing the folder or the store cannot be told apart, so callers also
    check the host where they can)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def _remove_killed(path: Path) -> None:
    """Temporary files beside `path` whose process is gone (killed before its rename)."""
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        pid = tmp.name.removeprefix(f".{path.name}.").removesuffix(".tmp")
        if pid.isdigit() and not process_alive(int(pid)):
            tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it replaces `path`, on error it goes
    (and a temporary file a killed process left beside `path` goes on the next write)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_killed(path)
    tmp = _beside(path)
    try:
        yield tmp
        reached("atomic_write")
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | Path, text: str) -> None:
    """`path.write_text(text)`, atomically (reports, JSON summaries, params.yaml)."""
    with atomic_file(path) as tmp:
        tmp.write_text(text)


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield a fresh temporary folder beside `path`; on success it takes the place of `path`.

    The swap is two renames (the old folder aside, the new one in) before the old one is
    deleted, so a kill at any point leaves the old folder or the new one, never neither: a
    folder left aside by a kill is put back on the next call."""
    path = Path(path)
    tmp, old = path.with_name(f".{path.name}.tmp"), path.with_name(f".{path.name}.old")
    if old.exists() and not path.exists():
        old.rename(path)  # a kill between the two renames: the old folder is still whole
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.rmtree(old, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    reached("atomic_write")
    if path.exists():
        path.rename(old)
    tmp.rename(path)
    shutil.rmtree(old, ignore_errors=True)


def write_table(df: pd.DataFrame, path: Path) -> None:
    # No index, fixed engine: the same frame gives the same bytes on every run.
    df.to_parquet(path, index=False, engine="pyarrow", compression="zstd")


def write_array(array: np.ndarray, path: Path) -> None:
    np.save(path, np.ascontiguousarray(array), allow_pickle=False)


def digest(values: object, length: int) -> str:
    """The first `length` hex digits of the SHA-256 of `values` as sorted JSON: the name of a
    study, a cached row file or a setting, equal exactly when the values are."""
    return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()[:length]


def sha256_file(path: str | Path) -> str:
    """The hex SHA-256 of a file, read in 1 MiB blocks (model files and SDI stores alike)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
