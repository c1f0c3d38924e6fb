"""The motor-angle → sphere-angle hysteresis that emerges from the simulated mechanism.

Sweeps go through the Rig protocol: a PD on the motor *encoder* (acquisition.sim.testing)
tracks a triangular motor angle command; the loop is truth sphere angle vs truth motor angle.
Targets: DESIGN §3 / report eq. 5.2 (ratio 0.3 when 0 was commanded; half-width ≈ 0.3 in
ratio, ≈1.7–1.9° of sphere angle near r = 0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import SimRig
from dhcvt.acquisition.sim.testing import run_motor_angle_profile, triangle_profile

PERIOD_S = 12.0
AMPLITUDE_RAD = 30.0  # motor angle, ≈ ±8.5° of sphere angle around r = 0


def sweep(period_s: float, n_periods: float, *, decay: float = 0.0, seed: int = 3, rig_name: str = "as-built"):
    p = load_rig_params(rig_name)
    rig = SimRig(p, seed=seed, encoder_noise=True)
    period = int(round(period_s / p.control_period_s))
    cmd = triangle_profile(int(n_periods * period), AMPLITUDE_RAD, period,
                           decay_per_period=decay, min_fraction=0.2)
    log = run_motor_angle_profile(rig, cmd)
    return p, period, log


def branch(u, y, sl, x):
    """Interpolate one monotone branch y(u) (samples ``sl``) at x."""
    uu, yy = u[sl], y[sl]
    order = np.argsort(uu)
    return np.interp(x, uu[order], yy[order])


@pytest.fixture(scope="module")
def major():
    p, period, log = sweep(PERIOD_S, 1.25)
    u, y = log["motor_angle_rad"], log["sphere_angle_rad"]
    down = slice(int(0.25 * period) + 200, int(0.75 * period))
    up = slice(int(0.75 * period) + 200, u.size)
    return p, period, log, u, y, up, down


@pytest.fixture(scope="module")
def minor():
    return sweep(PERIOD_S, 4.0, decay=0.2)


def half_width_at(p, u, y, up, down, x):
    y_up, y_dn = branch(u, y, up, x), branch(u, y, down, x)
    ratio_hw = float(p.ratio_map.ratio(y_dn) - p.ratio_map.ratio(y_up)) / 2
    return 0.5 * (y_dn - y_up), ratio_hw


def test_half_width_near_zero_ratio(major):
    p, period, log, u, y, up, down = major
    hw_rad, hw_ratio = half_width_at(p, u, y, up, down, 0.0)
    assert 0.2 <= hw_ratio <= 0.4
    assert 1.5 <= math.degrees(hw_rad) <= 2.1
    # the nominal rigid relation sits inside the loop: the loop is a lag, not an offset
    nominal = float(p.motor_to_sphere.sphere_angle_rad(0.0))
    assert branch(u, y, up, 0.0) < nominal < branch(u, y, down, 0.0)


def test_as_simulated_has_almost_no_hysteresis():
    """The report's simulation model (as-simulated) tracks the ratio: half-width < 0.03 in ratio."""
    p, period, log = sweep(PERIOD_S / 2, 1.25, rig_name="as-simulated")
    u, y = log["motor_angle_rad"], log["sphere_angle_rad"]
    down = slice(int(0.25 * period) + 200, int(0.75 * period))
    up = slice(int(0.75 * period) + 200, u.size)
    _, hw_ratio = half_width_at(p, u, y, up, down, 0.0)
    assert 0 <= hw_ratio < 0.03


def test_loop_is_rate_independent(major):
    """Report §5.4: a static hysteresis. Halving the sweep speed changes the width by < 5 %."""
    p, period, log, u, y, up, down = major
    hw_fast, _ = half_width_at(p, u, y, up, down, 0.0)
    p2, period2, log2 = sweep(2 * PERIOD_S, 1.25)
    u2, y2 = log2["motor_angle_rad"], log2["sphere_angle_rad"]
    hw_slow, _ = half_width_at(
        p2, u2, y2, slice(int(0.75 * period2) + 200, u2.size), slice(int(0.25 * period2) + 200, int(0.75 * period2)), 0.0
    )
    assert hw_slow == pytest.approx(hw_fast, rel=0.05)


def test_loop_is_smooth_without_stick_slip(major):
    p, period, log, u, y, up, down = major
    dy = np.diff(y)
    du = np.diff(u)
    nominal_step = np.max(np.abs(np.diff(log["motor_angle_cmd_rad"]))) / p.reconfiguration.reduction()
    # no slip jumps: the sphere never moves faster than the command drives it (plus 20 %)
    assert np.max(np.abs(dy)) < 1.2 * nominal_step
    # and never against the motor's direction (stick-slip would make it spring back), except
    # while the frame (inertia on the compliant transmission, mode ≈200 rad/s ≈ 30 ms) comes to
    # rest within 20 ms of a motor reversal
    against = (np.sign(dy) == -np.sign(du)) & (np.abs(dy) > 1e-3 * nominal_step)
    turn = np.flatnonzero(np.sign(du[1:]) != np.sign(du[:-1]))
    near_turn = np.zeros(du.size, dtype=bool)
    for k in turn:
        near_turn[k:k + 20] = True
    assert 2 <= turn.size <= 4  # the two command reversals (and the start), not encoder jitter
    assert not (against & ~near_turn).any()
    assert (against & near_turn).sum() < 15 * turn.size
    # the sphere moves continuously around r = 0 while the command moves (smooth, no sticking):
    # along the up branch, within ±20 rad of motor angle, every 100 ms the sphere advances
    sel = np.flatnonzero((np.arange(u.size) >= up.start) & (np.abs(u) < 20))
    steps = np.diff(y[sel][::100])
    assert np.all(steps > 0.2 * nominal_step * 100)


def test_loop_is_asymmetric(major):
    """A (classical) PI loop is point-symmetric about its centre; this one is not."""
    p, period, log, u, y, up, down = major
    ia, ib = int(np.argmax(u)), int(np.argmin(u))
    uc, yc = 0.5 * (u[ia] + u[ib]), 0.5 * (y[ia] + y[ib])
    x = np.linspace(-25, 25, 21)
    defect = branch(u, y, up, uc + x) + branch(u, y, down, uc - x) - 2 * yc
    assert math.degrees(np.max(np.abs(defect))) > 0.08  # measured ≈ 0.21°
    # rising lag and falling lead around the nominal relation differ too
    nominal = float(p.motor_to_sphere.sphere_angle_rad(0.0))
    lag_up = nominal - branch(u, y, up, 0.0)
    lead_down = branch(u, y, down, 0.0) - nominal
    assert abs(math.degrees(lag_up - lead_down)) > 0.15


def test_minor_loops_inside_the_major_loop(major, minor):
    p, period, log, u, y, up, down = major
    _, period2, log2 = minor
    u2, y2, cmd2 = log2["motor_angle_rad"], log2["sphere_angle_rad"], log2["motor_angle_cmd_rad"]
    d = np.diff(cmd2)
    reversals = np.flatnonzero(np.sign(d[1:]) != np.sign(d[:-1])) + 1
    inner = reversals[reversals > 1.2 * period2]
    assert inner.size >= 4
    for k in inner:
        lo, hi = branch(u, y, up, u2[k]), branch(u, y, down, u2[k])
        assert lo - 1e-4 < y2[k] < hi + 1e-4  # inside the major loop
    # each inner cycle is a loop with a width: at the middle of the motor range covered between
    # two reversals, the falling and the rising branch are apart
    for a, b, c in zip(inner[:-2], inner[1:-1], inner[2:], strict=True):
        mid = 0.5 * (u2[a] + u2[b])
        ya = branch(u2, y2, slice(a, b), mid)
        yb = branch(u2, y2, slice(b, c), mid)
        assert abs(ya - yb) > math.radians(0.2)


def _play(u: np.ndarray, w: float, y0: float) -> np.ndarray:
    out = np.empty_like(u)
    prev = y0
    for i, x in enumerate(u):
        prev = min(max(prev, x - w), x + w)
        out[i] = prev
    return out


def test_not_a_single_play_operator(minor):
    """The best single play operator (any width, gain and offset) misses by > 0.08° RMS."""
    _, period2, log2 = minor
    u, y = log2["motor_angle_rad"][::10], log2["sphere_angle_rad"][::10]
    best = math.inf
    for w in np.arange(0.0, 15.0, 0.1):
        P = _play(u, w, 0.0)
        A = np.column_stack([np.ones_like(P), P])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        best = min(best, float(np.sqrt(np.mean((A @ coef - y) ** 2))))
    assert math.degrees(best) > 0.08  # measured ≈ 0.2°, an eighth of the half-width


def test_ratio_stays_near_0_3_when_0_commanded_after_positive():
    """Report §5.3 eq. 5.2: 12/40 = 0.3 measured while 0 was commanded (fig. 5.7: the load moves
    while the flywheel is spun up). Ratio from encoder counts: Δload / Δflywheel."""
    p = load_rig_params("as-built")
    rig = SimRig(p, seed=5, encoder_noise=True)
    m_pos = float(p.motor_to_sphere.motor_angle_rad(p.ratio_map.sphere_angle_rad(1.5)))
    n = 7000
    cmd = np.zeros(n)
    cmd[:1000] = np.linspace(0, m_pos, 1000)
    cmd[1000:2000] = np.linspace(m_pos, 0, 1000)
    drive = np.where(np.arange(n) >= 3000, 1.0, 0.0)  # hand drill from 3 s
    log = run_motor_angle_profile(rig, cmd, drive_torque_Nm=drive)
    spec_f, spec_l = p.encoders["flywheel"], p.encoders["load"]
    a, b = 6000, 6999
    mod_f, mod_l = 1 << spec_f.counter_bits, 1 << spec_l.counter_bits
    dfly = ((int(log["flywheel_counts"][b]) - int(log["flywheel_counts"][a]) + mod_f // 2) % mod_f) - mod_f // 2
    dload = ((int(log["load_counts"][b]) - int(log["load_counts"][a]) + mod_l // 2) % mod_l) - mod_l // 2
    measured = (dload / spec_l.counts_per_rev) / (dfly / spec_f.counts_per_rev)
    assert dfly > 2000  # the flywheel turned
    assert 0.2 <= measured <= 0.4
    # while the controller's nominal view says ≈ 0
    nominal = float(p.ratio_map.ratio(p.motor_to_sphere.sphere_angle_rad(log["motor_angle_rad"][b])))
    assert abs(nominal) < 0.05
