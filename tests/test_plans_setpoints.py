"""Plans as set-points: the set-point streams say what the per-period plans decided.

For the plans whose references depend on time only, the set-point a plan makes for a period,
resolved as the target resolves it (``(1 − b)·start + b·ref``, the start value measured at the
first period), must be the very value the host-paced plan's ``control(t)`` returned for that
period: same floats, so the same physics. The vectorised schedule helpers must equal their
scalar definitions.
"""

from __future__ import annotations

import numpy as np
import pytest

from dhcvt.acquisition.control.profile import StrokeProfile
from dhcvt.acquisition.plan import RigInfo
from dhcvt.acquisition.plans import make_plan
from dhcvt.acquisition.plans.base import (
    RatioSchedule,
    ScheduleBuilder,
    smoothstep,
    smoothstep_array,
)
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import SimRig
from dhcvt.acquisition.target.blocks import MODE_MOTOR_ANGLE, MODE_RATIO

PARAMS = load_rig_params("as-built")
INFO = RigInfo(PARAMS.control_period_s, PARAMS.encoders, PARAMS)


def _resolve(b: float, start: float, ref: float) -> float:
    return ref if b == 1.0 else (1.0 - b) * start + b * ref


@pytest.mark.parametrize("name, options", [
    ("ratio-test", {}), ("sweep", {"n_cycles": 1}), ("minor-loops", {}), ("friction-sweep", {}),
    ("cpa", {"motion_time_s": 1.0}),
])
def test_set_points_resolve_to_what_the_host_paced_plan_decided(name, options):
    old = make_plan(name, **options)
    old.start(INFO)
    old.step(SimRig(PARAMS, seed=1, initial_ratio=0.4).read())  # the first sample sets the start values
    new = make_plan(name, **options)
    new.begin(INFO)
    n = new.end_period + 1
    sp = new.setpoints(0, n)
    t = sp["period"] * PARAMS.control_period_s
    checked = 0
    for k in range(1, n, 7):
        if name == "cpa" and t[k] >= old.options.motion_start_s:
            break  # the motion chain runs on the target (tested against the Python step elsewhere)
        decision = old.control(float(t[k]))
        row = sp[k]
        assert int(row["phase_index"]) == decision.phase_index
        if decision.motor_angle_cmd_rad is not None:
            assert int(row["control_mode"]) == MODE_MOTOR_ANGLE
            value = _resolve(float(row["ref_blend"]), old.initial_motor_angle_rad, float(row["motor_angle_ref_rad"]))
            assert value == decision.motor_angle_cmd_rad, (k, value, decision.motor_angle_cmd_rad)
        else:
            assert int(row["control_mode"]) == MODE_RATIO
            value = _resolve(float(row["ref_blend"]), old.initial_ratio, float(row["ratio_ref"]))
            assert value == decision.ratio_desired, (k, value, decision.ratio_desired)
        checked += 1
    assert checked > 100


def test_vectorised_schedule_profile_and_smoothstep_equal_their_scalar_definitions(rng):
    b = ScheduleBuilder(0.5, 0.0).ramp_to(2.0, 1.5).hold(0.3).step_to(-1.0).ramp_to(3.0, 0.7).hold(0.2)
    schedule: RatioSchedule = b.build()
    t = np.concatenate([rng.uniform(-1.0, 10.0, 2000), np.array(schedule.t_s)])  # knots included
    t.sort()
    values = schedule.values_at(t)
    slopes = schedule.slopes_at(t)
    fresh = b.build()
    assert [fresh(x) for x in t.tolist()] == values.tolist()
    assert [schedule.slope_per_s(x) for x in t.tolist()] == slopes.tolist()
    profile = StrokeProfile(stroke_rad=-3.0, stroke_time_s=1.5, dwell_s=0.4, n_strokes=5)
    tp = np.concatenate([rng.uniform(-1.0, 12.0, 2000), np.arange(0.0, 12.0, 0.95)])
    pos, vel, acc = profile.sample_array(tp)
    scalar = [profile.sample(x) for x in tp.tolist()]
    assert np.array_equal(pos, [s[0] for s in scalar]) and np.array_equal(vel, [s[1] for s in scalar])
    assert np.array_equal(acc, [s[2] for s in scalar])
    x = np.concatenate([rng.uniform(-0.5, 1.5, 500), [0.0, 1.0]])
    assert smoothstep_array(x).tolist() == [smoothstep(v) for v in x.tolist()]
