"""Plans as set-points: the vectorised schedule helpers equal their scalar definitions."""

from __future__ import annotations

import numpy as np

from dhcvt.acquisition.control.profile import StrokeProfile
from dhcvt.acquisition.plans.base import (
    RatioSchedule,
    ScheduleBuilder,
    smoothstep,
    smoothstep_array,
)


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
