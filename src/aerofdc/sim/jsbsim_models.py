"""JSBSim models as shipped, with the few patches this project needs, derived at run time.

The installed `jsbsim` package is the only source of model files; nothing from it is copied
into the repository. Patches (measured pitfalls, see DESIGN.md):
- `direct_thrust`: the shipped C130's turbine->propeller thruster gives no thrust; its
  turbine engines drive a `direct` thruster instead.
- `drop_io`: the 737 opens network sockets (`<input port=...>`) and some models declare
  `<output>` files; both are removed.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import jsbsim

PATCHES = ("direct_thrust", "drop_io")


def installed_root() -> Path:
    return Path(jsbsim.get_default_root_dir())


def _patch(tree: ET.ElementTree[ET.Element], patches: tuple[str, ...]) -> None:
    root = tree.getroot()
    for name in patches:
        if name not in PATCHES:
            raise ValueError(f"unknown JSBSim model patch {name!r}; known: {', '.join(PATCHES)}")
    if "drop_io" in patches:
        for tag in ("input", "output"):
            for element in root.findall(tag):
                root.remove(element)
    if "direct_thrust" in patches:
        for thruster in root.iter("thruster"):
            thruster.set("file", "direct")


def build_root(model: str, patches: tuple[str, ...], workdir: str | None = None) -> Path:
    """A JSBSim root folder holding `model` with `patches` applied; engines and systems
    are linked from the installed package. Returns the root path (a fresh temp folder)."""
    source = installed_root()
    model_dir = source / "aircraft" / model
    if not (model_dir / f"{model}.xml").is_file():
        raise FileNotFoundError(f"JSBSim model {model!r} is not in {source / 'aircraft'}")
    root = Path(tempfile.mkdtemp(prefix=f"jsbsim-{model}-", dir=workdir))
    for shared in ("engine", "systems", "scripts"):
        if (source / shared).exists():
            os.symlink(source / shared, root / shared)
    target = root / "aircraft" / model
    shutil.copytree(model_dir, target)
    tree = ET.parse(target / f"{model}.xml")
    _patch(tree, patches)
    tree.write(target / f"{model}.xml")
    return root
