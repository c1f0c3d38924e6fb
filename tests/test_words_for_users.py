"""Words for users: README, help text, docstrings and documents cite the requirement or its source.

A user of the package has no tracker in which to look an issue number up, so no text a user
reads refers to one (report sections, papers and equation numbers are the references).
"""

from __future__ import annotations

import argparse
import ast
import re
from pathlib import Path

import pytest

from dhcvt.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
LIBRARY_FOLDERS = ("hysteresis", "datasets", "ident", "acquisition", "validation", "dhcvt", "benchmarks",
                   "docs", "examples")
#: "issue 6", "issues 3 and 5", "issue #12", "issue-6": a tracker reference.
TRACKER_REFERENCE = re.compile(r"\bissues?[\s#-]*\d+", re.IGNORECASE)


def _help_texts(parser: argparse.ArgumentParser, words: tuple[str, ...] = ()) -> dict[str, str]:
    texts = {" ".join(("dhcvt",) + words): parser.format_help()}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                texts.update(_help_texts(sub, words + (name,)))
    return texts


def _docstrings(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    nodes = [tree] + [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]
    return [doc for node in nodes if (doc := ast.get_docstring(node))]


def test_the_help_walk_reaches_every_command() -> None:
    texts = _help_texts(build_parser())
    assert {"dhcvt fit friction", "dhcvt fit hysteresis", "dhcvt demo", "dhcvt datasets import"} <= set(texts)


def test_no_help_text_cites_an_issue_number() -> None:
    bad = {cmd: TRACKER_REFERENCE.findall(text) for cmd, text in _help_texts(build_parser()).items()}
    assert not {k: v for k, v in bad.items() if v}


@pytest.mark.parametrize("folder", LIBRARY_FOLDERS)
def test_no_docstring_cites_an_issue_number(folder: str) -> None:
    bad = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        for doc in _docstrings(path):
            bad += [f"{path.relative_to(ROOT)}: {m}" for m in TRACKER_REFERENCE.findall(doc)]
    assert not bad


def _written_by_the_build(path: Path) -> bool:
    rel = path.relative_to(ROOT / "docs").parts
    return rel[0] in {"api", "generated", "auto_examples", "_build"} or path.name in {"rig_keys.rst", "report_figures.rst"}


def test_no_document_cites_an_issue_number() -> None:
    docs = [ROOT / "README.md"] + [p for f in LIBRARY_FOLDERS for p in (ROOT / f).rglob("*.md")]
    # the manual's hand-written pages and the tutorials (pages the build writes come from these)
    docs += [p for p in (ROOT / "docs").glob("**/*.rst") if not _written_by_the_build(p)]
    docs += sorted((ROOT / "examples").rglob("*.py")) + sorted((ROOT / "examples").rglob("*.rst"))
    bad = [f"{p.relative_to(ROOT)}: {m}" for p in docs for m in TRACKER_REFERENCE.findall(p.read_text(encoding="utf-8"))]
    assert not bad


def test_the_pattern_finds_tracker_references() -> None:
    # the guard itself: it must catch the forms that were in use, and not ordinary words
    assert TRACKER_REFERENCE.findall("acceptance (issue 6), issue-6 options, issues 3 and 5, issue #12")
    assert not TRACKER_REFERENCE.findall("a warning is issued; re-issued at 6 s")
