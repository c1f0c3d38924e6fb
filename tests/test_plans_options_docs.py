"""Plan options are documented once: shared options in base.SHARED_OPTIONS, the rest per plan."""

from __future__ import annotations

import dataclasses
import inspect
import re
from collections import Counter
from dataclasses import dataclass

import pytest

from dhcvt.acquisition.plans import PLAN_CLASSES, PLAN_NAMES, plan_options
from dhcvt.acquisition.plans.base import SHARED_OPTIONS, PlanOptions

ENTRY = re.compile(r"^\s*([A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)*)\s+:\s+\S", re.MULTILINE)


def documented_names(doc: str) -> list[str]:
    """Option names of the numpydoc entries in a docstring's Parameters section."""
    section = doc.split("Parameters", 1)[1]
    section = re.split(r"\n\s*\w[\w ]*\n\s*-{3,}\n", section[section.index("\n", 1):], maxsplit=1)[0]
    names: list[str] = []
    for match in ENTRY.finditer(section):
        names += [n.strip() for n in match.group(1).split(",")]
    return names


@pytest.mark.parametrize("name", PLAN_NAMES)
def test_every_option_documented_exactly_once_in_help(name):
    options_class = PLAN_CLASSES[name].options_class
    counts = Counter(documented_names(options_class.__doc__))
    fields = [f.name for f in dataclasses.fields(options_class)]
    assert sorted(counts) == sorted(fields), name
    assert all(c == 1 for c in counts.values()), counts


def test_options_of_several_plans_are_in_the_shared_table_and_not_in_the_plans_source():
    owners = Counter(option for name in PLAN_NAMES for option in plan_options(name))
    shared = {option for option, n in owners.items() if n > 1}
    assert shared <= set(SHARED_OPTIONS), shared - set(SHARED_OPTIONS)
    for name in PLAN_NAMES:
        source_doc = inspect.getsource(PLAN_CLASSES[name].options_class).split('"""')[1]
        written = set(documented_names(source_doc))
        assert not written & set(SHARED_OPTIONS), f"{name} documents shared options again: {written & set(SHARED_OPTIONS)}"


@pytest.mark.parametrize("name", PLAN_NAMES)
def test_shared_entries_show_this_plans_default(name):
    options_class = PLAN_CLASSES[name].options_class
    defaults = options_class()
    doc = options_class.__doc__
    for option in set(plan_options(name)) & set(SHARED_OPTIONS):
        entry = doc.split(f"\n{option} : ", 1)[1].split("\n\n")[0]
        text = " ".join(entry.split())
        value = getattr(defaults, option)
        shown = f"{value:g}" if isinstance(value, float) else repr(value)
        assert f"Default: {shown}." in text, (name, option, text)
        assert " ".join(SHARED_OPTIONS[option].text.split()) in text


def test_shared_entry_goes_into_the_parameters_section_before_the_next_section():
    @dataclass(frozen=True)
    class ToyOptions(PlanOptions):
        """Options of a toy plan.

        Parameters
        ----------
        gain : float
            A gain, 1.

        Notes
        -----
        Nothing else.
        """

        gain: float = 2.0
        settle_s: float = 0.25

    doc = ToyOptions.__doc__
    assert doc.index("settle_s : float") < doc.index("Notes")
    assert doc.index("gain : float") < doc.index("settle_s : float")
    assert "Default: 0.25." in doc
    assert ToyOptions(settle_s=1.0).settle_s == 1.0 and ToyOptions().gain == 2.0

    @dataclass(frozen=True)
    class BareOptions(PlanOptions):
        rate_per_s: float = 0.5

    assert documented_names(BareOptions.__doc__) == ["rate_per_s"]
