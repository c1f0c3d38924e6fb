"""Build ``build/static/``: the ``dhcvt`` namespace as one folder tree, for static tools.

The project maps folders to packages (``[tool.setuptools.package-dir]`` in pyproject.toml:
``dhcvt.hysteresis`` is built from ``hysteresis/``, and so on). Python follows the mapping at
run time through setuptools' editable import hook; mypy, pyright and IDEs read folders, and from
the repository root they see ``dhcvt/`` without its mapped sub-packages. This script writes
``build/static/dhcvt/`` with symbolic links: one to each entry of ``dhcvt/`` and one to each
mapped folder, so the tree is the installed layout while every file stays the source file (an
error reported in ``build/static/dhcvt/hysteresis/models.py`` is in ``hysteresis/models.py``).
Links to folders pick up new modules at once; rerun the script when a file is added directly
under ``dhcvt/`` or the mapping changes. ``[tool.mypy] mypy_path`` and ``[tool.pyright]`` point
here (CONTRIBUTING.md).

Usage: ``python tools/static_tree.py`` (from anywhere; it finds the repository from its path).
"""

from __future__ import annotations

import os
import shutil
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TREE = ROOT / "build" / "static"


def package_dirs(pyproject: Path) -> dict[str, Path]:
    """Package name -> source folder, from the setuptools mapping (folders as named otherwise)."""
    with open(pyproject, "rb") as f:
        setuptools = tomllib.load(f)["tool"]["setuptools"]
    mapping = setuptools.get("package-dir", {})
    return {name: pyproject.parent / mapping.get(name, name.replace(".", "/"))
            for name in setuptools["packages"] if name in mapping or "." not in name}


def build(root: Path = ROOT, tree: Path = TREE) -> Path:
    """Write the link tree under ``tree`` (replacing an old one); return its top package folder."""
    dirs = package_dirs(root / "pyproject.toml")
    top = [name for name in dirs if "." not in name]
    if len(top) != 1:
        raise SystemExit(f"{root / 'pyproject.toml'}: expected one top-level package, got {top}")
    (name,) = top
    if tree.exists():
        shutil.rmtree(tree)
    package = tree / name
    package.mkdir(parents=True)
    mapped = {sub.rpartition(".")[2]: path for sub, path in dirs.items() if sub.count(".") == 1}
    for entry in sorted(dirs[name].iterdir()):
        if entry.name not in mapped and entry.name != "__pycache__":
            os.symlink(os.path.relpath(entry, package), package / entry.name)
    for sub, path in sorted(mapped.items()):
        os.symlink(os.path.relpath(path, package), package / sub)
    return package


if __name__ == "__main__":
    print(f"static tree: {build().relative_to(ROOT)}", file=sys.stderr)
