"""The compiled step's build: compiled once into a cache keyed by the sources, loaded by ctypes;
without a compiler one clear message and the Python reference step."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_target_control import PARAMS, _compensator, _cpa_plan, _run_on_target

from dhcvt.acquisition.target import cstep, sim_target


@pytest.mark.skipif(cstep.find_compiler() is None, reason="no C compiler")
def test_the_library_is_built_once_per_source_hash(tmp_path, monkeypatch):
    monkeypatch.setenv("DHCVT_CACHE_DIR", str(tmp_path))
    first = cstep.build()
    assert first.parent == tmp_path and first.exists()
    stamp = first.stat().st_mtime_ns
    assert cstep.build() == first and first.stat().st_mtime_ns == stamp  # cached: not compiled again
    files = cstep.source_files()
    files["dhcvt_layout.c"] += "\n/* changed */\n"
    monkeypatch.setattr(cstep, "source_files", lambda: files)
    assert cstep.build() != first  # other sources, another build


def test_without_a_compiler_the_simulator_runs_the_reference_step_and_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setenv("DHCVT_CACHE_DIR", str(tmp_path))  # an empty cache: nothing built yet
    monkeypatch.setattr(cstep, "find_compiler", lambda: None)
    monkeypatch.setattr(sim_target, "_COMPILER_WARNED", False)
    cstep.library.cache_clear()
    try:
        with pytest.raises(cstep.CompilerNotFoundError, match="install one"):
            cstep.build()
        target = sim_target.SimTarget(PARAMS, seed=3)
        plan = _cpa_plan(_compensator("analytic"), motion_time_s=0.1)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            _, _, out = _run_on_target(plan, target, block=500)
        assert not target.compiled and target.control_step["runs"] == "python reference"
        assert "no C compiler found" in target.control_step["reason"]
        messages = [str(w.message) for w in caught]
        assert sum("apt install gcc" in m for m in messages) == 1, messages
        assert np.all(np.isfinite(out["motor_torque_Nm"]))
    finally:
        cstep.library.cache_clear()
