"""The package's layers (docs/development.md, "Where the code lives"): a module imports only from
its own layer or the ones below it, lazy imports included, and no two modules import each
other."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "aerofdc"
# lowest first; a top-level module or a subpackage, by its first name under aerofdc
LAYERS = [
    {"__init__", "errors", "progress", "killpoints"},
    {"config"},
    {"io", "tracking", "artifacts"},
    {"data"},
    {"sim"},
    {"nets"},
    {"pruning", "explain"},
    {"logs", "deploy"},
    {"report"},
    {"registry"},
    {"stages"},
    {"studies"},
    {"params", "cli"},
]


def _name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> int:
    head = module.split(".")[1] if "." in module else "__init__"
    return next(i for i, names in enumerate(LAYERS) if head in names)


def _imports(path: Path) -> set[str]:
    """The aerofdc modules `path` imports (`from aerofdc.x import y` names aerofdc.x.y when
    that is a module, else aerofdc.x)."""
    modules = {_name(p) for p in PACKAGE.rglob("*.py")}
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [
                f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module
                for a in node.names
            ]
        found.update(n for n in names if n in modules and n != "aerofdc")
    return found


GRAPH = {_name(p): _imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


def test_every_module_has_a_layer():
    for module in GRAPH:
        _layer(module)  # StopIteration names a module no layer holds


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_a_module_imports_nothing_above_its_layer(module):
    above = sorted(m for m in GRAPH[module] if _layer(m) > _layer(module))
    assert not above, f"{module} (layer {_layer(module)}) imports from higher layers: {above}"


def test_no_import_cycle():
    done: set[str] = set()

    def visit(module: str, path: list[str]) -> None:
        if module in path:
            raise AssertionError(" -> ".join([*path[path.index(module) :], module]))
        if module in done:
            return
        for other in GRAPH.get(module, ()):
            visit(other, [*path, module])
        done.add(module)

    for module in GRAPH:
        visit(module, [])


def test_only_cli_prints():
    """Modules log (aerofdc.progress shows it, `progress.command` a `python -m` command's lines
    and its one-line error); the `aerofdc` command's output is cli.py's, the one module that
    prints."""
    found = {
        _name(p): [
            node.lineno
            for node in ast.walk(ast.parse(p.read_text()))
            if isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id == "print"
        ]
        for p in sorted(PACKAGE.rglob("*.py"))
        if p.name != "cli.py"
    }
    assert not {m: lines for m, lines in found.items() if lines}, found


def test_a_python_m_module_logs_under_the_package():
    """A module run as `python -m` is `__main__` there: its logger must be named
    `aerofdc.<module>`, or aerofdc.progress shows none of its lines."""
    found = [
        _name(p)
        for p in sorted(PACKAGE.rglob("*.py"))
        if '__name__ == "__main__"' in (text := p.read_text()) and "getLogger(__name__)" in text
    ]
    assert not found, f"logging under __main__ when run as a command: {found}"


def test_report_paths_are_spelt_in_artifacts_only():
    """No `reports / "name"` outside artifacts.py: every report file is named there once."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "artifacts.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.BinOp)
                and isinstance(node.op, ast.Div)
                and ast.unparse(node.left).split(".")[-1] == "reports"
                and isinstance(node.right, ast.Constant | ast.JoinedStr)
            ):
                found.append(f"{_name(path)}:{node.lineno}")
    assert not found, f"report paths spelt outside artifacts.py: {found}"
