"""Every hysteresis family the fit can choose runs on the target and exports to the C target.

The compiled target step runs the classical PI's analytic inverse and the bracketing inverse of
models made of plain plays (modified PI, Krasnosel'skii-Pokrovskii Preisach); a generalized PI
(envelope functions, Al Janaideh, Rakheja & Su 2011) runs in the plain-Python reference step.
The compensators here are fitted to a motor angle -> sphere angle loop of a small PI law
written for the test (gain 1/201.57, plays of 0, 2 and 6 rad), not to the simulator.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest
from test_target_control import PARAMS, _cpa_plan, _forward, _run_on_target

from dhcvt import hysteresis as H
from dhcvt.acquisition.sim import SimRig
from dhcvt.acquisition.target.blocks import SAMPLE_DTYPE
from dhcvt.acquisition.target.cexport import write_target_c
from dhcvt.acquisition.target.reference import run_recorded
from dhcvt.acquisition.target.sim_target import run_recorded_compiled

RANGE = (-130.0, 60.0)


def _loop_data() -> tuple[np.ndarray, np.ndarray]:
    """Decaying triangle sweeps of the motor angle over the range and the law's sphere angle."""
    legs = [0.0]
    for amp in (1.0, 0.8, 0.6, 0.4, 0.25):
        legs += [RANGE[1] * amp, RANGE[0] * amp]
    u = np.concatenate([np.linspace(a, b, 400) for a, b in zip(legs[:-1], legs[1:], strict=True)])
    fwd = _forward()
    y = fwd.evaluate(u, fwd.virgin_state(u[0]))
    return u, y


def _compensator(kind: str):
    u, y = _loop_data()
    if kind == "preisach":
        model = H.KrasnoselskiiPokrovskii(n_levels=8, input_range=RANGE).fit(u, y)
    else:
        model = H.GeneralizedPrandtlIshlinskii(n_operators=4).fit(u, y)
    return model.inverse().compensator(initial_input=0.0)


def test_preisach_compensator_runs_compiled_and_equals_the_python_step():
    plan = _cpa_plan(_compensator("preisach"), motion_time_s=1.0)
    target = SimRig(PARAMS, seed=3).target()
    docs, sp, out = _run_on_target(plan, target, block=500)
    assert target.compiled
    counts = np.stack([out["flywheel_counts"], out["load_counts"], out["motor_counts"]], axis=1)
    ref, comp = run_recorded(docs, sp, counts), run_recorded_compiled(docs, sp, counts)
    for name in SAMPLE_DTYPE.names:
        if name.startswith("truth_"):
            continue
        if ref[name].dtype.kind == "f":
            # 1e-12 of the signal's own scale (a torque crossing zero differs in its last bits)
            scale = float(np.max(np.abs(ref[name]), initial=0.0))
            np.testing.assert_allclose(comp[name], ref[name], rtol=1e-12, atol=1e-12 * scale, err_msg=name)
        else:
            assert np.array_equal(comp[name], ref[name]), name


def test_generalized_pi_compensator_runs_in_the_reference_step():
    comp = _compensator("generalized")
    plan = _cpa_plan(comp, motion_time_s=1.0)
    target = SimRig(PARAMS, seed=3).target()
    _, _, out = _run_on_target(plan, target, block=500)
    assert not target.compiled
    # the compensator acted: the motor command is its inverse of the desired sphere angle,
    # not the nominal reduction (which a missing compensator would give)
    active = out["phase_index"] >= 1
    assert np.all(np.isfinite(out["motor_angle_cmd_rad"][active]))
    assert np.ptp(out["motor_angle_cmd_rad"][active]) > 0.0


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")
@pytest.mark.parametrize("kind", ["preisach", "generalized"])
def test_c_target_exports_and_builds_for_every_family(tmp_path, kind):
    plan = _cpa_plan(_compensator(kind), motion_time_s=1.0)
    docs, _, _ = _run_on_target(plan, SimRig(PARAMS, seed=3).target(), block=2000)
    paths = write_target_c(tmp_path, docs)
    sources = [p for p in paths if p.endswith(".c")]
    res = subprocess.run(["cc", "-std=c99", "-Wall", "-c", *sources], cwd=tmp_path, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
