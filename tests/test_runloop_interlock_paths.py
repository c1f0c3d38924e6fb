"""The interlocks' fast path (float time, int counts) and full validation agree, and the
estimates follow their defining formulas (appendix A.2 reduction, eq. 5.1 ratio)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dhcvt.acquisition.errors import InterlockTripped
from dhcvt.acquisition.interlocks import InterlockLimits, Interlocks
from dhcvt.acquisition.rig import EncoderSpec, RigCommand, RigSample

ENC = {"flywheel": EncoderSpec(2000, 16), "load": EncoderSpec(2000, 32), "motor": EncoderSpec(2000, 32)}
LIMITS = InterlockLimits(motor_torque_limit_Nm=0.5, max_flywheel_speed_rad_per_s=100.0,
                         drive_torque_limit_Nm=2.0)


def _samples(rng, n=300):
    # flywheel at ~30 rad/s on a 16-bit counter (wraps every 2**16 counts), motor wandering
    fly = np.cumsum(rng.integers(5, 15, n)) % (1 << 16)
    motor = np.cumsum(rng.integers(-3, 4, n)) % (1 << 32)
    load = np.cumsum(rng.integers(0, 5, n)) % (1 << 32)
    return [RigSample(k * 0.001, int(f), int(ld), int(m), {"x_rad": float(k)})
            for k, (f, ld, m) in enumerate(zip(fly, load, motor, strict=True))]


def _as_float_counts(s):
    return RigSample(s.t_s, float(s.flywheel_counts), float(s.load_counts), float(s.motor_counts), s.truth)


def _trace(samples):
    il = Interlocks(LIMITS, ENC, 0.001)
    out = []
    for s in samples:
        il.check_sample(s)
        il.check_step(RigCommand(0.1, 0.5), (1.0, 2.0))
        out.append((il.flywheel_speed_rad_per_s, il.motor_angle_rad, il.sphere_angle_rad, il.ratio))
    return out


def test_float_counts_take_the_full_path_with_the_same_estimates(rng):
    samples = _samples(rng)
    assert _trace(samples) == _trace([_as_float_counts(s) for s in samples])


def test_estimates_follow_their_formulas(rng):
    samples = _samples(rng)
    trace = _trace(samples)
    # unwrapped counts by the shortest signed step; speed over a 10-period window
    fly = np.unwrap(np.array([s.flywheel_counts for s in samples], float), period=1 << 16)
    motor = np.unwrap(np.array([s.motor_counts for s in samples], float), period=2.0**32)
    motor = motor - (2.0**32 if samples[0].motor_counts >= 2**31 else 0.0)
    k = 150
    speed = 2 * math.pi * (fly[k] - fly[k - 10]) / 2000 / (samples[k].t_s - samples[k - 10].t_s)
    assert trace[k][0] == pytest.approx(speed, rel=1e-12)
    motor_angle = 2 * math.pi * motor[k] / 2000
    assert trace[k][1] == pytest.approx(motor_angle, rel=1e-12, abs=1e-15)
    phi = LIMITS.sphere_angle_at_motor_zero_rad + motor_angle / LIMITS.motor_to_sphere_reduction
    assert trace[k][2] == pytest.approx(phi, rel=1e-12)
    assert trace[k][3] == pytest.approx(float(LIMITS.ratio_map.ratio(phi)), rel=1e-9)


@pytest.mark.parametrize("counts, match", [
    ((1.5, 0, 0), "flywheel_counts is 1.5, not an integer count"),
    ((math.nan, 0, 0), "interlock non_finite: flywheel_counts is nan"),
    ((0, 0, -1), r"motor_counts is -1, outside the counter range \[0, 4294967296\)"),
    ((1 << 16, 0, 0), r"flywheel_counts is 65536, outside the counter range \[0, 65536\)"),
    ((0, None, 0), "missing load_counts"),
])
def test_malformed_counts_trip_the_watchdog_by_name(counts, match):
    il = Interlocks(LIMITS, ENC, 0.001)
    with pytest.raises(InterlockTripped, match=match):
        il.check_sample(RigSample(0.0, *counts))


@pytest.mark.parametrize("t_s, match", [(math.inf, "non_finite: sample time t_s is inf"),
                                        (None, "missing its time t_s")])
def test_bad_time_trips(t_s, match):
    with pytest.raises(InterlockTripped, match=match):
        Interlocks(LIMITS, ENC, 0.001).check_sample(RigSample(t_s, 0, 0, 0))


@pytest.mark.parametrize("command, match", [
    (RigCommand(0.5 * (1 + 1e-6), 0.0), "torque_limit: commanded motor torque"),
    (RigCommand(0.0, -2.1), "torque_limit: commanded drive torque"),
    (RigCommand(math.inf, 0.0), "non_finite: commanded motor_torque_Nm is inf"),
    (RigCommand(0, math.nan), "non_finite: commanded drive_torque_Nm is nan"),
])
def test_bad_commands_trip(command, match):
    with pytest.raises(InterlockTripped, match=match):
        Interlocks(LIMITS, ENC, 0.001).check_step(command)


def test_int_command_at_the_limit_passes_and_is_held():
    il = Interlocks(LIMITS, ENC, 0.001)
    il.check_step(RigCommand(0, 2))  # ints take the full path; the drive limit is inclusive
    assert (il._motor_torque_cmd_Nm, il._drive_torque_cmd_Nm) == (0.0, 2.0)


def test_non_finite_truth_among_finite_trips_by_key():
    il = Interlocks(LIMITS, ENC, 0.001)
    with pytest.raises(InterlockTripped, match="truth value 'b_rad' is -inf"):
        il.check_sample(RigSample(0.0, 0, 0, 0, {"a_rad": 1e308, "b_rad": -math.inf, "c_rad": 1.0}))
    # huge but finite values whose sum overflows do not trip
    Interlocks(LIMITS, ENC, 0.001).check_sample(RigSample(0.0, 0, 0, 0, {"a_J": 1.7e308, "b_J": 1.7e308}))
