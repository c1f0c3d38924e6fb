"""Shared fixtures (seeded random generators, never the global one) and how tests share workers."""

from __future__ import annotations

import inspect
import os
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """A generator seeded per test, so every test is reproducible on its own."""
    return np.random.default_rng(20261213)


TESTS = Path(__file__).resolve().parent


def _shares_a_fixture(item: pytest.Item) -> bool:
    """True when the test uses a fixture of this suite that outlives one test (module, class or
    session scope: a recorded run, a fit, the demo), which is made once per worker process."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    for name in info.names_closure:
        for fixturedef in info.name2fixturedefs.get(name, ()):
            if fixturedef.scope == "function":
                continue
            source = inspect.getsourcefile(fixturedef.func)
            if source and Path(source).resolve().is_relative_to(TESTS):
                return True
    return False


def pytest_collection_modifyitems(config, items):
    # With `-n N --dist loadgroup` (pyproject): the tests of a module that share a fixture run on
    # one worker, so that fixture is made once; every other test goes to whichever worker is free,
    # so one module's long independent tests do not queue on one worker while the other idles.
    for item in items:
        if item.get_closest_marker("xdist_group") is None and _shares_a_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
    if os.environ.get("DHCVT_RIG_ADDRESS"):
        return
    skip = pytest.mark.skip(reason="hardware test: set DHCVT_RIG_ADDRESS to run against a rig")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def sim_dataset(tmp_path_factory):
    """Record a plan on the simulator through the real run loop, once per session and options.

    ``sim_dataset(plan, rig="as-built", seed=0, truth=("sphere_angle_rad",), **options)``
    returns the dataset directory. The truth channels are for the tests' own checks only;
    identification code drops them (``Dataset.without_truth``).
    """
    cache: dict[tuple, object] = {}

    def make(plan: str, *, rig: str = "as-built", seed: int = 0, truth: tuple[str, ...] = ("sphere_angle_rad",),
             **options):
        key = (plan, rig, seed, tuple(truth), tuple(sorted(options.items())))
        if key not in cache:
            from dhcvt.acquisition.backends import make_rig
            from dhcvt.acquisition.plans import make_plan
            from dhcvt.acquisition.run_loop import run_plan

            path = tmp_path_factory.mktemp(plan.replace("-", "_")) / "dataset"
            backend = make_rig("sim", rig=rig, seed=seed)
            try:
                result = run_plan(backend, make_plan(plan, **options), path, progress=False,
                                  truth_channels=tuple(truth))
            finally:
                backend.close()
            assert result.status == "complete", result.reason
            cache[key] = path
        return cache[key]

    return make


#: Shortened identification runs shared by the tests (rate-independent models only see the
#: sequence of inputs, so faster triangles and fewer levels keep the physics and cut the time).
MINOR_LOOPS_SHORT = {"rate_per_s": 0.5, "amplitudes": (1.5, 0.6), "centres": (0.0, 1.5, -1.5), "forc_count": 1}
