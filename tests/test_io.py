"""Atomic writes: a failed or killed write never leaves a half-written file or folder."""

from __future__ import annotations

import pytest

from aerofdc.io import atomic_dir, atomic_file, write_text


def test_a_failed_file_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "report.md"
    write_text(target, "old\n")
    with pytest.raises(RuntimeError), atomic_file(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert target.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["report.md"]


def test_a_new_folder_takes_the_old_ones_place(tmp_path):
    target = tmp_path / "models"
    for content in ("old", "new"):
        with atomic_dir(target) as tmp:
            (tmp / "model.pt").write_text(content)
    assert (target / "model.pt").read_text() == "new" and [p.name for p in tmp_path.iterdir()] == [
        "models"
    ]


def test_a_kill_between_the_two_renames_keeps_the_old_folder(tmp_path):
    target = tmp_path / "models"
    aside = tmp_path / ".models.old"  # the old folder moved aside, the new one not yet in place
    aside.mkdir()
    (aside / "model.pt").write_text("old")
    with pytest.raises(RuntimeError), atomic_dir(target):
        raise RuntimeError("this run fails too")
    assert (target / "model.pt").read_text() == "old" and not aside.exists()
