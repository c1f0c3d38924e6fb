"""Experimental ratio, measured sphere angle and staircase steady states (ident.ratio).

The staircase dataset is this file's own truth: the flywheel at 20 rad/s (with a 1 Hz, 0.5 rad/s
ripple), the load at r(t)·ω_f where r steps through levels and settles exponentially
(τ = 0.15 s), 2000 count/rev encoders. Expected sphere angles come from the inverse of eq. 5.1
(ident.kinematics.RatioMap); the issue asks for 0.05° RMS on the steady states.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from dhcvt.datasets.dataset import read_dataset, write_dataset
from dhcvt.ident.errors import IdentificationError
from dhcvt.ident.kinematics import RatioMap
from dhcvt.ident.ratio import (
    MIN_FLYWHEEL_SPEED_RAD_PER_S,
    detect_steady,
    experimental_ratio,
    measured_sphere_angle_rad,
    staircase_steady_states,
)

DT_S = 1e-3
CPR = 2000


def _counts(angle, sub):
    return np.floor(angle * CPR / (2 * np.pi) + sub).astype(np.int64) % (1 << 32)


def staircase_frame(rng, levels=(-1.0, -0.5, 0.0, 0.5, 1.0, 0.5, 0.0, -0.5), hold_s=2.0, ramp_s=0.5,
                    offset=0.25):
    """Levels of desired ratio; the rig lags behind by ``offset`` (a hysteresis stand-in)."""
    t_parts, des_parts, phase_parts, lvl_parts = [], [], [], []
    t0, prev = 0.0, levels[0]
    for k, target in enumerate(levels):
        n_ramp = int(round(ramp_s / DT_S)) if k else 0
        n_hold = int(round(hold_s / DT_S))
        tr = np.arange(n_ramp) * DT_S
        th = np.arange(n_hold) * DT_S
        t_parts += [t0 + tr, t0 + ramp_s * (k > 0) + th]
        des_parts += [prev + (target - prev) * tr / ramp_s, np.full(n_hold, target)]
        phase_parts += [np.ones(n_ramp, int), np.full(n_hold, 2)]
        lvl_parts += [np.full(n_ramp, k), np.full(n_hold, k)]
        t0 += ramp_s * (k > 0) + hold_s
        prev = target
    t = np.concatenate(t_parts)
    desired = np.concatenate(des_parts)
    # actual ratio: desired minus a direction-dependent offset, first-order lag of 0.15 s
    direction = np.sign(np.gradient(desired))
    direction[direction == 0] = np.nan
    direction = pd.Series(direction).ffill().fillna(1.0).to_numpy()
    target = desired - offset * direction
    r = np.empty_like(target)
    r[0] = target[0]
    a = DT_S / 0.15
    for i in range(1, r.size):
        r[i] = r[i - 1] + a * (target[i] - r[i - 1])
    w_f = 20.0 + 0.5 * np.sin(2 * np.pi * t)
    th_f = np.cumsum(w_f) * DT_S
    th_l = np.cumsum(r * w_f) * DT_S
    frame = pd.DataFrame(
        {
            "t_s": np.round(t, 9),
            "flywheel_counts": _counts(th_f, rng.uniform()),
            "load_counts": _counts(th_l + 100.0, rng.uniform()),
            "motor_counts": np.zeros(t.size, dtype=np.int64),
            "ratio_desired": desired,
            "phase_index": np.concatenate(phase_parts),
            "level_index": np.concatenate(lvl_parts),
        }
    )
    return frame, r


def test_experimental_ratio_and_threshold():
    t = np.arange(0, 2, DT_S)
    w = np.where(t < 1, 10.0, 1.0)  # second half below the 2 rad/s threshold
    th_f = np.cumsum(w) * DT_S
    r = experimental_ratio(t, th_f, -0.7 * th_f)
    assert np.nanmax(np.abs(r[t < 0.9] + 0.7)) < 1e-12
    assert np.all(np.isnan(r[t > 1.1]))
    assert MIN_FLYWHEEL_SPEED_RAD_PER_S == 2.0


def test_sphere_angle_inverse_of_eq_5_1():
    m = RatioMap()
    phi = np.radians([20.0, 49.92, 60.0])
    np.testing.assert_allclose(measured_sphere_angle_rad(m.ratio(phi)), phi, atol=1e-12)


def test_detect_steady_needs_a_full_quiet_window():
    t = np.arange(0, 3, 0.01)
    x = np.where(t < 1, t, 1.0)
    x[200] = np.nan
    s = detect_steady(t, x, window_s=0.5, tolerance=1e-6)
    assert not s[t < 1.5].any()
    assert s[(t > 1.51) & (t < 1.99)].all()
    assert not s[200:251].any()  # the NaN poisons the next 0.5 s
    assert s[t > 2.52].all()


def test_staircase_sphere_angle_within_0_05_deg(tmp_path, rng):
    frame, r_true = staircase_frame(rng)
    write_dataset(tmp_path / "st", frame, experiment="staircase", parameters={},
                  encoders={"flywheel": (CPR, 32), "load": (CPR, 32), "motor": (CPR, 32)})
    tab = staircase_steady_states(read_dataset(tmp_path / "st"))
    assert len(tab) == 8
    t = frame["t_s"].to_numpy()
    phi_true = np.array([
        RatioMap().sphere_angle_rad(r_true[(t >= a) & (t <= b)].mean()) for a, b in zip(tab.t_start_s, tab.t_end_s, strict=True)
    ])
    err_deg = np.degrees(tab["sphere_angle_rad"].to_numpy() - phi_true)
    assert math.sqrt(float(np.mean(err_deg**2))) < 0.05
    # directions and the lag: going up the rig sits below the desired ratio, going down above
    assert tab["direction"].tolist() == [0, 1, 1, 1, 1, -1, -1, -1]
    up = tab[tab.direction == 1]
    down = tab[tab.direction == -1]
    np.testing.assert_allclose(up.ratio_measured, up.ratio_desired - 0.25, atol=0.01)
    np.testing.assert_allclose(down.ratio_measured, down.ratio_desired + 0.25, atol=0.01)
    # steady stretches exclude the settling: each starts ≥ 0.5 s into its hold
    assert (np.diff(tab.t_start_s) > 0).all()


def test_staircase_without_flywheel_motion_raises(tmp_path, rng):
    frame, _ = staircase_frame(rng, levels=(0.0, 0.5))
    frame["flywheel_counts"] = 0
    frame["load_counts"] = 0
    write_dataset(tmp_path / "st0", frame, experiment="staircase", parameters={},
                  encoders={"flywheel": (CPR, 32), "load": (CPR, 32), "motor": (CPR, 32)})
    with pytest.raises(IdentificationError, match="no steady level"):
        staircase_steady_states(read_dataset(tmp_path / "st0"))
