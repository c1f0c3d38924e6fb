"""Shared fixtures: seeded random generators (never the global one)."""

from __future__ import annotations

import os

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """A generator seeded per test, so every test is reproducible on its own."""
    return np.random.default_rng(20261213)


def pytest_collection_modifyitems(config, items):
    if os.environ.get("DHCVT_RIG_ADDRESS"):
        return
    skip = pytest.mark.skip(reason="hardware test: set DHCVT_RIG_ADDRESS to run against a rig")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)
