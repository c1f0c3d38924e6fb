"""Control layers: servo PD design (report eq. 4.6–4.14), margins, torque abstraction (eq. 4.2),
ratio controller, motion profile, encoder channel. Plant-free checks; closed loops on the
simulator are in tests/test_control_closed_loop.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dhcvt.acquisition.control import (
    CoulombViscousFeedForward,
    EncoderChannel,
    FlywheelDrive,
    FlywheelDriveParams,
    RatioController,
    RatioControllerParams,
    ServoPD,
    ServoPDParams,
    StrokeProfile,
    TorqueAbstraction,
    TorqueAbstractionParams,
    design_servo_pd,
    loop_margins,
    modified_servo_pd,
    ratio_rate_per_s,
    rule_of_thumb_phase_margin_deg,
)
from dhcvt.acquisition.control.servo import max_acceleration_rad_per_s2
from dhcvt.acquisition.rig import EncoderSpec
from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.ident.kinematics import MotorToSphere, RatioMap

I_F = 0.0155  # report table 4.2 / appendix A.1, kg·m²
I_L = 6.3e-4  # report §4.3, kg·m²


# --- servo PD: report eq. 4.6-4.14 ---------------------------------------------------------


def test_servo_design_reproduces_report_eq_4_7_to_4_13():
    d = design_servo_pd()  # h_m = 4 rad, t_m = 2 s, β = 10, e_max = 0.5 mrad, I = 2.38e-3
    assert d.crossover_rad_per_s == pytest.approx(224.9, abs=0.05)  # eq. 4.7
    assert d.proportional_gain_Nm_per_rad == pytest.approx(38.06, abs=0.03)  # eq. 4.10
    assert d.zero_time_constant_s == pytest.approx(0.0141, abs=5e-5)  # eq. 4.11
    assert d.pole_time_constant_s == pytest.approx(0.00141, abs=5e-6)  # eq. 4.12
    assert d.derivative_gain_Nm_s_per_rad == pytest.approx(0.5366, abs=2e-3)  # eq. 4.13


def test_eq_4_7_misprint_and_eq_4_6_units():
    # eq. 4.7 as printed (e_max = 0.00005) would give 711 rad/s, not 224.9.
    d = design_servo_pd(max_tracking_error_rad=0.00005)
    assert d.crossover_rad_per_s == pytest.approx(math.sqrt(8 * math.sqrt(10) / 0.00005), rel=1e-12)
    assert d.crossover_rad_per_s > 700
    # eq. 4.6: 4·h/t = 8 (as printed) vs the kinematic 4·h/t² = 4 rad/s².
    assert max_acceleration_rad_per_s2(4.0, 2.0, acceleration_rule="report") == 8.0
    assert max_acceleration_rad_per_s2(4.0, 2.0, acceleration_rule="kinematic") == 4.0
    assert StrokeProfile().max_acceleration_rad_per_s2 == 4.0
    with pytest.raises(InvalidParameterError, match="acceleration_rule"):
        max_acceleration_rad_per_s2(acceleration_rule="bogus")


def test_modified_tuning_eq_4_14():
    m = modified_servo_pd()
    assert m.proportional_gain_Nm_per_rad == 9.0
    assert m.derivative_gain_Nm_s_per_rad == pytest.approx(0.1269, abs=1e-4)  # 9·0.0141
    assert m.pole_time_constant_s == pytest.approx(0.00094, abs=1e-6)  # 0.0141/15


def test_phase_margin_rule_of_thumb_closed_form():
    # Rules of thumb put |L| = 1 at ω_c exactly and PM = asin((β-1)/(β+1)).
    d = design_servo_pd()
    m = loop_margins(d, 2.38e-3)
    assert m.crossover_rad_per_s == pytest.approx(d.crossover_rad_per_s, rel=1e-9)
    assert m.phase_margin_deg == pytest.approx(math.degrees(math.asin(9 / 11)), abs=1e-9)
    assert m.phase_margin_deg == pytest.approx(54.90, abs=0.01)  # report prints 55.23°
    assert rule_of_thumb_phase_margin_deg(10.0) == pytest.approx(m.phase_margin_deg, abs=1e-9)


def test_phase_margin_modified_tuning_computed_values():
    # Our closed-form values (cubic in ω²) on P = 1/(2.38e-3 s²); report: 75 rad/s, 44.59°.
    m = loop_margins(modified_servo_pd(), 2.38e-3)
    assert m.crossover_rad_per_s == pytest.approx(73.78, abs=0.01)
    assert m.phase_margin_deg == pytest.approx(42.16, abs=0.01)
    # Independently: |L(jω_c)| = 1 and the phase by direct evaluation.
    p = modified_servo_pd()
    w = m.crossover_rad_per_s
    L = p.frequency_response(w) / (2.38e-3 * (1j * w) ** 2)
    assert abs(L) == pytest.approx(1.0, abs=1e-9)
    assert 180 + math.degrees(np.angle(L)) == pytest.approx(m.phase_margin_deg, abs=1e-9)


def test_servo_pd_tustin_matches_continuous_response():
    # Tustin: exact at DC, and at ω the discrete response equals C at the warped ω_a = (2/T)tan(ωT/2).
    p = modified_servo_pd()
    T = 1e-3
    pd = ServoPD(p, T)
    from dhcvt.acquisition.control.servo import tustin_lead_lag

    b0, b1, a1 = tustin_lead_lag(p, T)
    assert (b0 + b1) / (1 + a1) == pytest.approx(p.proportional_gain_Nm_per_rad, rel=1e-12)
    w = 300.0
    z = np.exp(1j * w * T)
    Cz = (b0 + b1 / z) / (1 + a1 / z)
    wa = 2 / T * math.tan(w * T / 2)
    assert Cz == pytest.approx(complex(p.frequency_response(wa)), rel=1e-12)
    # Runner: a unit error step gives b0 at first sample ... settles at K_p; reset restores.
    pd.step(0.0)
    first = pd.step(1.0)
    assert first == pytest.approx(b0, rel=1e-12)
    for _ in range(200):
        last = pd.step(1.0)
    assert last == pytest.approx(9.0, rel=1e-6)
    pd.reset()
    assert pd.step(0.0) == 0.0


def test_servo_params_validation_names_parameter():
    with pytest.raises(InvalidParameterError, match="zero_time_constant_s must exceed"):
        ServoPDParams(1.0, 0.001, 0.01)
    with pytest.raises(InvalidParameterError, match="proportional_gain_Nm_per_rad"):
        ServoPDParams(-1.0, 0.01, 0.001)
    d = design_servo_pd()
    assert ServoPDParams.from_dict(d.to_dict()) == d


# --- torque abstraction: eq. 4.2 -----------------------------------------------------------


def _rigid_load_acceleration(r: float, r_dot: float, w_f: float) -> float:
    """Eq. 4.1 with ω_l = r·ω_f: φ̈_l = (I_f/I_l)(ṙ/r³)ω_l / (1 + I_f/(I_l r²))."""
    k = I_F / I_L
    w_l = r * w_f
    return k * (r_dot / r**3) * w_l / (1 + k / r**2)


@settings(max_examples=60, deadline=None)
@given(
    tau=st.floats(-0.05, 0.05),
    r=st.floats(0.05, 3.5),
    w_f=st.floats(5.0, 60.0),
)
def test_eq_4_2_inverts_eq_4_1(tau, r, w_f):
    # The ratio rate of eq. 4.2 produces exactly the desired load torque through eq. 4.1.
    rd = ratio_rate_per_s(tau, r, w_f, I_F, I_L)
    assert I_L * _rigid_load_acceleration(r, rd, w_f) == pytest.approx(tau, rel=1e-9, abs=1e-15)


@settings(max_examples=60, deadline=None)
@given(tau=st.floats(-1.0, 1.0), w_f=st.floats(-80.0, 80.0), r0=st.floats(-3.5, 3.5))
def test_torque_abstraction_sign_and_bounds(tau, w_f, r0):
    params = TorqueAbstractionParams(I_F, I_L, max_ratio_rate_per_s=2.0, min_flywheel_speed_rad_per_s=2.0)
    layer = TorqueAbstraction(params, dt_s=0.001)
    layer.reset(r0)
    r = r0
    for _ in range(20):
        r_new = layer.step(tau, w_f)
        assert params.ratio_min <= r_new <= params.ratio_max
        assert abs(r_new - r) <= 2.0 * 0.001 + 1e-15  # rate limit
        if abs(w_f) < 2.0:
            assert r_new == r  # no actuation with the flywheel (nearly) stopped
        elif tau * w_f > 0:
            assert r_new >= r  # ṙ has the sign of τ_ad·ω_f (eq. 4.2: r² + I_f/I_l > 0)
        elif tau * w_f < 0:
            assert r_new <= r
        r = r_new


def test_torque_abstraction_no_actuation_at_zero_speed_and_bounds_reached():
    layer = TorqueAbstraction(TorqueAbstractionParams(I_F, I_L), dt_s=0.001)
    layer.reset(0.3)
    assert layer.step(1.0, 0.0) == 0.3 and not layer.actuating
    assert layer.step(1.0, 1.99) == 0.3
    assert layer.step(1.0, float("nan")) == 0.3
    for _ in range(5000):
        r = layer.step(1.0, 30.0)
    assert r == 3.5  # bounded, not beyond
    r = layer.step(-1e-4, 30.0)
    assert r < 3.5  # and leaves the bound at once when the torque reverses (no wind-up)


# --- ratio controller ----------------------------------------------------------------------


class _RecordingCompensator:
    def __init__(self):
        self.calls: list[float] = []
        self.resets = 0

    def step(self, desired_sphere_angle_rad: float) -> float:
        self.calls.append(desired_sphere_angle_rad)
        return 123.0

    def reset(self) -> None:
        self.resets += 1


def _controller(**kw):
    p = RatioControllerParams.design(reflected_inertia_at_motor_kg_m2=2e-5, motor_torque_limit_Nm=0.5)
    return RatioController(p, RatioMap(), MotorToSphere(), 0.001, **kw)


def test_ratio_controller_nominal_map_and_hook():
    c = _controller()
    m = RatioMap()
    out = c.step(1.0, 0.0)
    phi = float(m.sphere_angle_rad(1.0))
    assert out.sphere_angle_desired_rad == pytest.approx(phi)
    assert out.motor_angle_cmd_rad == pytest.approx(float(MotorToSphere().motor_angle_rad(phi)))
    assert out.motor_torque_Nm > 0  # positive error → positive torque (rig sign convention)
    comp = _RecordingCompensator()
    c = _controller(compensator=comp)
    assert comp.resets == 1
    out = c.step(1.0, 0.0)
    assert comp.calls == [pytest.approx(phi)]
    assert out.motor_angle_cmd_rad == 123.0
    c.reset()
    assert comp.resets == 2
    with pytest.raises(InvalidParameterError, match="compensator must have step"):
        _controller(compensator=object())


def test_ratio_controller_clamps_ratio_and_torque():
    c = _controller()
    out = c.step(10.0, 0.0)
    assert out.ratio_desired == 3.5
    assert abs(out.motor_torque_Nm) <= 0.5 and out.saturated


def test_ratio_controller_design_bandwidth():
    p = RatioControllerParams.design(2e-5, 0.5, bandwidth_rad_per_s=100.0, beta=10.0)
    pd = ServoPDParams(p.proportional_gain_Nm_per_rad, p.zero_time_constant_s, p.pole_time_constant_s)
    m = loop_margins(pd, 2e-5)
    assert m.crossover_rad_per_s == pytest.approx(100.0, rel=1e-9)
    assert p.integral_time_constant_s == pytest.approx(2 * math.sqrt(10) / 100.0)
    assert RatioControllerParams.from_dict(p.to_dict()) == p


def test_ratio_controller_closes_loop_on_rigid_motor(rng):
    # Rigid inertia J with Coulomb friction and a constant load torque: the PID (with integral)
    # brings the motor to the command; the step response settles within ≈ 10/ω_c.
    J = 2e-5
    c = _controller()
    theta, omega = 0.0, 0.0
    target_ratio = 0.5
    cmd = float(MotorToSphere().motor_angle_rad(RatioMap().sphere_angle_rad(target_ratio)))
    dt_sub = 1e-4
    for _ in range(1000):
        out = c.step(target_ratio, theta + rng.normal(0, 1e-4))
        for _ in range(10):
            friction = 0.02 * math.tanh(omega / 0.01)
            omega += dt_sub * (out.motor_torque_Nm - friction - 0.01) / J
            theta += dt_sub * omega
    assert theta == pytest.approx(cmd, abs=0.01 * abs(cmd))


# --- helpers --------------------------------------------------------------------------------


def test_stroke_profile_kinematics():
    p = StrokeProfile(stroke_rad=4.0, stroke_time_s=2.0, dwell_s=1.0, n_strokes=2)
    t = np.arange(0.0, 8.0, 1e-3)
    x = np.array([p.position_rad(ti) for ti in t])
    v = np.array([p.velocity_rad_per_s(ti) for ti in t])
    assert x.max() == pytest.approx(4.0, abs=1e-5) and x[-1] == 0.0
    assert np.abs(v).max() == pytest.approx(4.0, abs=1e-2)  # 2·h/t
    # velocity is the derivative of position (to first order)
    assert np.allclose(np.gradient(x, t), v, atol=5e-3)
    a = np.array([p.acceleration_rad_per_s2(ti) for ti in t])
    assert set(np.unique(np.abs(a))) == {0.0, 4.0}


def test_encoder_channel_follows_wrapping_counter():
    spec = EncoderSpec(counts_per_rev=2000, counter_bits=12)
    ch = EncoderChannel(spec, 0.001)
    true_counts = np.arange(-100, 9000, 7)  # crosses the 4096 range twice, starts negative
    for c in true_counts:
        angle, _ = ch.update(int(c) % 4096)
    assert angle == pytest.approx(2 * math.pi * true_counts[-1] / 2000)
    assert ch.velocity_rad_per_s == pytest.approx(2 * math.pi * 7 / 2000 / 0.001, rel=1e-3)


def test_feedforward_objects():
    ff = CoulombViscousFeedForward(0.1, 0.002, 0.5, fraction=0.5)
    assert ff.torque_Nm(30.0) == pytest.approx(0.5 * (0.1 * math.tanh(60.0) + 0.06))
    assert ff.torque_Nm(-30.0) == pytest.approx(-ff.torque_Nm(30.0))
    with pytest.raises(InvalidParameterError, match="fraction"):
        CoulombViscousFeedForward(0.1, fraction=2.0)
    drill = FlywheelDrive(FlywheelDriveParams(gain_Nm_s_per_rad=0.05, integral_time_s=1.0, torque_limit_Nm=0.5), 0.001)
    assert drill.torque_Nm(36.0, 35.0) == pytest.approx(0.05 + 0.05 * 0.001)  # P + one step of I
    drill.reset()
    assert drill.torque_Nm(36.0, 50.0) == 0.0  # a drill does not brake
    assert drill.torque_Nm(36.0, -100.0) == 0.5
    # Integral action removes the offset against a constant friction on a flywheel
    # (P alone would settle at (0.5·36.65 − 0.3)/0.504 = 35.8 rad/s).
    drill = FlywheelDrive(FlywheelDriveParams(torque_limit_Nm=0.5), 0.001)
    w = 0.0
    for _ in range(20000):
        w += 0.001 * (drill.torque_Nm(36.65, w) - 0.3 - 0.004 * w) / 0.0155
    assert w == pytest.approx(36.65, abs=0.01)
