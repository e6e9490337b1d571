"""dvc.yaml cannot drift from the code: every stage depends on each module its entry point
imports, directly or through other modules, lazy imports inside functions included."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "aerofdc"


def _module_file(name: str) -> Path | None:
    """The file of an aerofdc module (aerofdc.x or aerofdc.x.y), or None for another package."""
    if name != "aerofdc" and not name.startswith("aerofdc."):
        return None
    path = PACKAGE.joinpath(*name.split(".")[1:])
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


def _imported(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):  # every node: imports inside functions too
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)  # `from aerofdc import x`
    return names


def import_closure(entry: Path) -> set[Path]:
    """The aerofdc module files `entry` reaches by imports."""
    seen: set[Path] = set()
    todo = [entry]
    while todo:
        for name in _imported(todo.pop()):
            parts = name.split(".")
            for depth in range(
                1, len(parts) + 1
            ):  # importing a.b.c runs a/__init__ and a/b/__init__
                path = _module_file(".".join(parts[:depth]))
                if path is not None and path.is_file() and path not in seen:
                    seen.add(path)
                    todo.append(path)
    return seen


def _stages() -> list[tuple[str, list[str], str]]:
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    out = []
    for name, stage in stages.items():
        body = stage.get("do", stage)  # a foreach stage keeps cmd and deps under `do`
        out.append((name, body.get("deps", []), body["cmd"]))
    return out


@pytest.mark.parametrize(("stage", "deps", "cmd"), _stages(), ids=[s[0] for s in _stages()])
def test_each_stage_depends_on_every_module_it_imports(stage, deps, cmd):
    entry = ROOT / next(word for word in cmd.split() if word.startswith("pipelines/"))
    assert str(entry.relative_to(ROOT)) in deps, (
        f"{stage}: its script {entry.name} is not a dependency"
    )
    covered = [ROOT / d for d in deps]
    missing = sorted(
        str(p.relative_to(ROOT))
        for p in import_closure(entry)
        if not any(p == c or c in p.parents for c in covered)
    )
    assert not missing, f"{stage}: dvc.yaml deps miss modules it imports: {missing}"
