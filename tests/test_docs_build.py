"""The manual builds from the sources with warnings as errors, tutorials and API pages included.

One ``sphinx-build -W --keep-going -b html`` into a temporary directory (the tutorials on their
short settings), then checks on what it wrote: every public name of the four libraries has its
page, each tutorial's page holds its figures, and the CLI reference lists every command.

The test command of README.md builds the manual as a step of its own before the tests (so that
its time shows apart from theirs) and names the output in ``DHCVT_DOCS_BUILT``; the checks then
read that build instead of building again. The step stops the command if the build warns.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
NEEDED = ("sphinx", "numpydoc", "sphinx_gallery", "myst_parser", "furo", "sphinx-mathjax-offline")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(any(importlib.util.find_spec(m) is None for m in NEEDED),
                       reason="the docs tools are not installed (pip install -e '.[docs]')"),
]


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    prebuilt = os.environ.get("DHCVT_DOCS_BUILT")
    if prebuilt:
        out = Path(prebuilt).resolve()
        assert (out / "index.html").is_file(), (
            f"DHCVT_DOCS_BUILT={prebuilt}: no index.html there; expected the output directory of "
            "sphinx-build -W --keep-going -b html docs DIR (unset it to build here)")
        return out
    out = tmp_path_factory.mktemp("html")
    env = dict(os.environ, DHCVT_DOCS_QUICK="1", DHCVT_DOCS_RERUN="1", MPLBACKEND="Agg")
    env.pop("DHCVT_DOCS_FULL", None)
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-j", "auto", "-b", "html", str(DOCS), str(out)],
        capture_output=True, text=True, env=env, timeout=600, cwd=ROOT,
    )
    assert proc.returncode == 0, f"sphinx-build failed:\n{proc.stderr[-6000:]}"
    return out


def test_every_public_name_has_an_api_page(built: Path) -> None:
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        import generate
    finally:
        sys.path.remove(str(DOCS / "_ext"))
    missing = []
    for package in generate.PACKAGES:
        modules = generate.public_modules(package)
        pkg = modules[0]
        for module in modules:
            for name in generate.public_names(module):
                if not (built / "generated" / f"{module.__name__}.{name}.html").exists():
                    missing.append(f"{module.__name__}.{name}")
        for name in getattr(pkg, "__all__", ()):
            target = generate.where_defined(pkg, name, modules)
            if not (built / "generated" / f"{target}.html").exists():
                missing.append(f"{package}.{name} -> {target}")
    assert not missing, f"public names without an API page: {missing}"


def test_tutorials_ran_and_show_their_figures(built: Path) -> None:
    scripts = sorted((ROOT / "examples").glob("plot_*.py"))
    assert scripts
    no_compiler = not any(shutil.which(c) for c in ("cc", "gcc", "clang"))
    for script in scripts:
        page = built / "auto_examples" / f"{script.stem}.html"
        if no_compiler and "c_target" in script.stem:
            assert not page.exists()  # the build leaves out what it cannot run
            continue
        assert page.exists(), f"no page for {script.name}"
        html = page.read_text(encoding="utf-8")
        figures = sorted(p for p in (built / "_images").glob(f"sphx_glr_{script.stem}_*.png")
                         if not p.name.endswith("_thumb.png"))
        assert figures, f"{script.name} made no figure"
        assert all(f.name in html for f in figures), f"{script.name}: a figure is not on its page"


def test_cli_reference_lists_every_command(built: Path) -> None:
    from dhcvt.cli import _command_modules

    html = (built / "cli.html").read_text(encoding="utf-8")
    for mod in _command_modules():
        words = " ".join(mod.COMMAND)
        assert f"dhcvt {words}" in html, f"'dhcvt {words}' missing from the CLI reference"


def test_pages_load_nothing_from_the_network(built: Path) -> None:
    # Read offline: no script, style sheet, image or font from another host.
    remote = re.compile(r"""<(?:script|link|img)\b[^>]*\b(?:src|href)=["'](?:https?:)?//""", re.I)
    offenders = sorted(str(p.relative_to(built)) for p in built.rglob("*.html")
                       if remote.search(p.read_text(encoding="utf-8")))
    assert not offenders, f"pages that load from the network: {offenders[:10]}"
    css = [p for p in (built / "_static").rglob("*.css") if "url(http" in p.read_text(encoding="utf-8")]
    assert not css, f"style sheets that load from the network: {css}"


def test_math_is_typeset_by_the_local_mathjax(built: Path) -> None:
    # A docstring equation reaches its page as MathJax input, and the page loads MathJax (with
    # the fonts it asks for) from the build's own files.
    page = built / "generated" / "dhcvt.hysteresis.generalized_parameters.GeneralizedPIParameters.html"
    html = page.read_text(encoding="utf-8")
    assert 'class="math' in html
    # (a rebuild into the same directory adds Sphinx's ``?v=<checksum>`` to the address)
    scripts = re.findall(r'<script[^>]*src="([^"?]*tex-chtml\.js)(?:\?[^"]*)?"', html)
    assert scripts, "the page does not load MathJax"
    loader = (page.parent / scripts[0]).resolve()
    assert loader.is_file() and loader.stat().st_size > 500_000, f"{scripts[0]} is not the MathJax component"
    fonts = loader.parent / "output" / "chtml" / "fonts" / "woff-v2"
    assert (fonts / "MathJax_Main-Regular.woff").is_file() and (fonts / "MathJax_Math-Italic.woff").is_file()
