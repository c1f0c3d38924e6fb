"""tools/static_tree.py: the link tree static tools read holds every module of the namespace."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def static_tree():
    spec = importlib.util.spec_from_file_location("static_tree", ROOT / "tools" / "static_tree.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["static_tree"] = module
    spec.loader.exec_module(module)
    yield module
    del sys.modules["static_tree"]


def _modules_in(package: Path) -> dict[str, Path]:
    """Module name -> resolved source file, walking the tree as a static tool does."""
    out = {}
    for folder, dirs, files in os.walk(package, followlinks=True):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        for file in files:
            if not file.endswith(".py"):
                continue
            path = Path(folder) / file
            parts = path.relative_to(package.parent).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path.resolve()
    return out


def test_tree_holds_each_module_at_its_import_name(static_tree, tmp_path):
    package = static_tree.build(ROOT, tmp_path / "static")
    found = _modules_in(package)
    for name in ("dhcvt.cli", "dhcvt.hysteresis.models", "dhcvt.acquisition.control.servo",
                 "dhcvt.datasets.dataset", "dhcvt.validation.runs", "dhcvt.ident"):
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.origin is not None
        assert found[name] == Path(spec.origin).resolve(), name
    # only packages of the namespace: no package-data folder turns into a module
    assert all(name.split(".")[0] == "dhcvt" for name in found)
    assert (package / "py.typed").exists()


def test_tree_is_rebuilt_from_scratch(static_tree, tmp_path):
    tree = tmp_path / "static"
    package = static_tree.build(ROOT, tree)
    stale = package / "gone.py"
    stale.write_text("")
    static_tree.build(ROOT, tree)
    assert not stale.exists()


def test_mapping_of_a_project_written_for_the_test(static_tree, tmp_path):
    (tmp_path / "top").mkdir()
    (tmp_path / "top" / "__init__.py").write_text("")
    (tmp_path / "stuff").mkdir()
    (tmp_path / "stuff" / "__init__.py").write_text("")
    (tmp_path / "stuff" / "deep").mkdir()
    (tmp_path / "stuff" / "deep" / "__init__.py").write_text("")
    (tmp_path / "pyproject.toml").write_text(
        '[tool.setuptools]\npackages = ["top", "top.sub", "top.sub.deep"]\n'
        '[tool.setuptools.package-dir]\n"top" = "top"\n"top.sub" = "stuff"\n'
    )
    package = static_tree.build(tmp_path, tmp_path / "build" / "static")
    assert set(_modules_in(package)) == {"top", "top.sub", "top.sub.deep"}
    assert (package / "sub").resolve() == (tmp_path / "stuff").resolve()
