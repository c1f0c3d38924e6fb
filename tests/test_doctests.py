"""Run the docstring examples of every library module (they document units and equations).

The libraries install as ``dhcvt.<package>`` from their own folders, so the examples are
collected by import name here rather than by file path (``--doctest-modules`` would import
``hysteresis/models.py`` as a top-level ``hysteresis`` package, a second copy of the module).
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

PACKAGES = (
    "dhcvt.hysteresis",
    "dhcvt.datasets",
    "dhcvt.ident",
    "dhcvt.acquisition",
    "dhcvt.validation",
    "dhcvt",
)


def _modules() -> list[str]:
    names: list[str] = []
    for pkg_name in PACKAGES:
        pkg = importlib.import_module(pkg_name)
        names.append(pkg_name)
        for info in pkgutil.walk_packages(pkg.__path__, prefix=pkg_name + "."):
            if info.name.endswith("__main__"):
                continue
            names.append(info.name)
    return sorted(set(names))


MODULES = _modules()


def test_every_library_package_is_collected() -> None:
    # a module in each package, so that a packaging change cannot silently drop one
    for pkg_name in PACKAGES[:-1]:
        assert any(m.startswith(pkg_name + ".") for m in MODULES), pkg_name


@pytest.mark.parametrize("module_name", MODULES)
def test_docstring_examples(module_name: str) -> None:
    module = importlib.import_module(module_name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = finder.find(module, module_name)
    for test in tests:
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{module_name}: {result.failed} of {result.attempted} docstring examples failed"
