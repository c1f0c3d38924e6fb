"""Every hysteresis family the fit can choose runs in the one compiled C step, configured at run time.

The compensators are fitted to a motor angle -> sphere angle loop of a small PI law written for
the test (gain 1/201.57, plays of 0, 2 and 6 rad), not to the simulator: a classical PI (analytic
inverse), a modified PI and a KP Preisach model (bracketing inverse over packed channels), and a
generalized PI with tanh envelopes (Al Janaideh, Rakheja & Su 2011; bracketing over generalized
plays when its envelopes differ, else the analytic inverse). Each runs in process with the
simulator's physics (software in the loop); the C step's outputs on the recorded counters are then
compared, output by output, with the plain-Python reference step (the definition).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_target_control import PARAMS, _cpa_plan, _forward, _run_on_target

from dhcvt import hysteresis as H
from dhcvt.acquisition.target import cstep
from dhcvt.acquisition.target.blocks import SAMPLE_DTYPE
from dhcvt.acquisition.target.layout import FAMILY_NAMES, header_fields, pack_documents
from dhcvt.acquisition.target.reference import run_recorded
from dhcvt.acquisition.target.sim_target import SimTarget, run_recorded_compiled

pytestmark = pytest.mark.skipif(not cstep.available(), reason="no C compiler")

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


def family_compensator(kind: str) -> H.Compensator:
    """A compensator of the family ``kind`` fitted to the test's own loop."""
    u, y = _loop_data()
    if kind == "preisach":
        model = H.KrasnoselskiiPokrovskii(n_levels=8, input_range=RANGE).fit(u, y)
    elif kind == "modified":
        model = H.ModifiedPrandtlIshlinskii(n_operators=4).fit(u, y)
    elif kind == "classical":
        model = H.PrandtlIshlinskii(n_operators=4).fit(u, y)
    else:
        model = H.GeneralizedPrandtlIshlinskii(n_operators=4).fit(u, y)
    return model.inverse().compensator(initial_input=0.0)


def assert_same_outputs(ref: np.ndarray, comp: np.ndarray, rtol: float = 1e-9) -> None:
    """Every non-truth output equal: integers exactly, floats to ``rtol`` of the signal's scale."""
    for name in SAMPLE_DTYPE.names:
        if name.startswith("truth_"):
            continue
        a, b = ref[name], comp[name]
        if a.dtype.kind == "f":
            scale = float(np.max(np.abs(a), initial=0.0))
            np.testing.assert_allclose(b, a, rtol=rtol, atol=rtol * scale, err_msg=name)
        else:
            assert np.array_equal(a, b), name


@pytest.mark.parametrize("kind, family", [("classical", "classical PI"), ("modified", "modified PI"),
                                          ("preisach", "KP Preisach"), ("generalized", "generalized PI")])
def test_every_family_runs_in_the_c_step_and_equals_the_python_step(kind, family):
    comp = family_compensator(kind)
    plan = _cpa_plan(comp, motion_time_s=1.0)
    target = SimTarget(PARAMS, seed=3)
    docs, sp, out = _run_on_target(plan, target, block=500)
    assert target.compiled and target.control_step["compensator_family"] == family
    assert FAMILY_NAMES[header_fields(pack_documents(docs))["family"]] == family
    counts = np.stack([out["flywheel_counts"], out["load_counts"], out["motor_counts"]], axis=1)
    ref = run_recorded(docs, sp, counts)
    assert_same_outputs(ref, run_recorded_compiled(docs, sp, counts))
    assert_same_outputs(ref, out)  # the in-process run (C step + physics callback) commanded the same
    # the compensator acted: the motor command is its inverse, not the nominal reduction
    active = out["phase_index"] >= 1
    assert np.ptp(out["motor_angle_cmd_rad"][active]) > 0.0


def test_the_same_sim_target_runs_compensator_a_then_b_of_another_family():
    """One loaded library, two layouts: nothing is rebuilt to change the compensator."""
    target = SimTarget(PARAMS, seed=3)
    hashes = []
    for kind, family in (("preisach", "KP Preisach"), ("generalized", "generalized PI")):
        plan = _cpa_plan(family_compensator(kind), motion_time_s=0.5)
        docs, _, _ = _run_on_target(plan, target, block=500)
        step = target.control_step
        assert step["runs"] == "C" and step["compensator_family"] == family
        hashes.append(step["layout_sha256"])
        assert step["layout_sha256"] == cstep.CStep(pack_documents(docs)).layout_sha256
    assert hashes[0] != hashes[1]
