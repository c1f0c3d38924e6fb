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


def _profile_by_numpy(profile: StrokeProfile, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The profile by whole-array numpy operations (how the set-points were computed before the
    compiled pass): the bytes the compiled pass must give, signed zeros included."""
    import math

    with np.errstate(invalid="ignore"):  # an infinite time: NaN
        k = np.floor_divide(t, profile.period_s)
    tau = t - k * profile.period_s - profile.dwell_s
    resting = t <= 0.0
    k = np.where(resting, 0.0, k)
    if profile.n_strokes is not None:
        beyond = k >= profile.n_strokes
        k = np.where(beyond, float(profile.n_strokes), k)
        resting = resting | beyond
    tau = np.where(resting, -1.0, tau)
    h, tm = profile.stroke_rad, profile.stroke_time_s
    even = np.fmod(k, 2.0) == 0.0
    start, direction = np.where(even, 0.0, h), np.where(even, 1.0, -1.0)
    a = profile.max_acceleration_rad_per_s2 * math.copysign(1.0, h) if h != 0 else 0.0
    r = tm - tau
    first = tau < 0.5 * tm
    s = np.where(first, 0.5 * a * tau * tau, h - 0.5 * a * r * r)
    v = np.where(first, a * tau, a * r)
    acc = np.where(first, a, -a)
    dwelling = tau < 0.0
    s, v, acc = (np.where(dwelling, 0.0, x) for x in (s, v, acc))
    return start + direction * s, direction * v, direction * acc


def test_profile_of_an_array_is_bit_for_bit_the_elementwise_numpy_form(rng):
    """The compiled pass over an array of times writes the bytes whole-array numpy writes: the
    CPA's own times (1 kHz from the motion start), stroke and half-stroke boundaries, random
    times, negative ones, and times that are not finite (NaN out, not an error)."""
    profiles = [StrokeProfile(), StrokeProfile(stroke_rad=-3.0, stroke_time_s=1.5, dwell_s=0.4, n_strokes=5),
                StrokeProfile(stroke_rad=2.5, stroke_time_s=0.7, dwell_s=0.0), StrokeProfile(stroke_rad=0.0),
                StrokeProfile(n_strokes=0)]
    for profile in profiles:
        edges = np.arange(0, 30) * profile.period_s
        t = np.concatenate([np.arange(-2000, 60000) * 1e-3, rng.uniform(-5.0, 80.0, 5000), edges,
                            edges + profile.dwell_s + 0.5 * profile.stroke_time_s, np.nextafter(edges, -1.0),
                            [np.nan, np.inf, -np.inf, -0.0, 0.0, 5e-324]])
        got = profile.sample_array(t)
        want = _profile_by_numpy(profile, t)
        assert np.signbit(want[1][want[1] == 0.0]).any() or profile.stroke_rad == 0.0 or profile.n_strokes == 0
        for g, w in zip(got, want, strict=True):
            assert g.dtype == np.float64 and g.shape == t.shape
            assert g.tobytes() == w.tobytes()
        assert [np.shape(x) for x in profile.sample_array(np.float64(1.25))] == [(), (), ()]
        assert np.isnan(profile.sample_array(np.array([np.nan]))[0]).all()


def _cpa_row_by_table(plan, t: float) -> tuple:
    """One CPA set-point row from table 5.1 read period by period (the scalar definition)."""
    from dhcvt.acquisition.plans.base import smoothstep
    from dhcvt.acquisition.target import blocks as B

    o = plan.options
    half = 0.5 * o.init_time_s
    if t < o.init_time_s:
        phase = 0
    elif t < o.spin_up_start_s:
        phase = 1
    elif t < o.motion_start_s:
        phase = 2
    else:
        phase = 3
    ratio, blend = 0.0, 1.0
    if t < half:
        ratio, blend = o.init_peak_ratio, smoothstep(t / half)
    elif t < o.init_time_s:
        ratio = (1.0 - smoothstep((t - half) / half)) * o.init_peak_ratio
    position = acceleration = 0.0
    if phase == 3:
        position, _, acceleration = plan.profile.sample(t - o.motion_start_s)
    flags = B.FLAG_COMPENSATION if plan.compensator is not None else 0
    flags |= B.FLAG_MOTION_GAINS if phase == 3 else (B.FLAG_RATIO_FEEDBACK if o.ratio_feedback else 0)
    return (B.MODE_LOAD_ANGLE if phase == 3 else B.MODE_RATIO,
            {2: B.DRIVE_SPEED, 3: B.DRIVE_FRICTION_FF}.get(phase, B.DRIVE_OFF), flags, phase,
            ratio, blend, position, acceleration, o.flywheel_speed_rad_per_s if phase == 2 else 0.0)


def test_cpa_setpoint_blocks_of_any_size_follow_table_5_1_period_by_period(rng):
    from dhcvt.acquisition.plan import RigInfo
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.rig_params import load_rig_params
    from dhcvt.acquisition.sim import SimRig

    rig = SimRig(load_rig_params("as-built"))
    info = RigInfo(control_period_s=rig.control_period_s, encoders=rig.encoders, parameters=rig.parameters)
    names = ("control_mode", "drive_mode", "flags", "phase_index", "ratio_ref", "ref_blend", "load_angle_ref_rad",
             "load_accel_ref_rad_per_s2", "flywheel_speed_ref_rad_per_s")
    for options in ({}, {"ratio_feedback": True, "init_time_s": 0.5, "spin_up_start_s": 0.5, "motion_start_s": 1.25}):
        plan = make_plan("cpa", motion_time_s=3.0, **options)
        plan.begin(info)
        n_total = int(plan.end_period) + 1
        cuts = np.unique(np.concatenate([[0, n_total], rng.integers(0, n_total, 12),
                                         [int(round(x / plan.dt_s)) for x in (0.25, 1.0, 2.0, 4.0, 10.0) if x / plan.dt_s < n_total]]))
        made = np.concatenate([plan.setpoints(int(a), int(b - a)) for a, b in zip(cuts[:-1], cuts[1:], strict=True)])
        assert made["period"].tolist() == list(range(n_total))
        expected = [_cpa_row_by_table(plan, k * plan.dt_s) for k in range(n_total)]
        for j, name in enumerate(names):
            assert made[name].tolist() == [row[j] for row in expected], (options, name)
