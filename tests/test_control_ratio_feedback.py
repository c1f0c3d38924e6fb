"""The ratio feedback on top of the feed-forward (report §6.2 rec. 1): PI, anti-windup, hold.

Unit tests on a small plant written for the test (its own linear ratio map and a first-order
sphere with a static feed-forward error), then end to end on the as-built simulator: a compensator
fitted from a short minor-loops run (encoder data only) in the staircase, with and without the
feedback, scored from the encoder counters (``ident.validation_metrics``).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from dhcvt.acquisition.control import RatioController, RatioControllerParams
from dhcvt.acquisition.control.ratio_feedback import RatioFeedback, RatioFeedbackParams
from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.ident.kinematics import MotorToSphere, RatioMap

DT = 0.001
PHI_AT_ZERO = 0.7          # the test plant's own map: r = (φ − 0.7)/0.08
SLOPE = 0.08


def phi_of_ratio(r: float) -> float:
    return PHI_AT_ZERO + SLOPE * r


class SpherePlant:
    """φ̇ = (φ_cmd + bias − φ)/τ: the sphere follows its command with a lag and a static error
    (what an imperfect feed-forward leaves); the flywheel turns at ``w_f``, the load at r·w_f."""

    def __init__(self, bias_rad: float, tau_s: float = 0.01, w_f: float = 20.0, noise: float = 0.0, rng=None):
        self.phi = phi_of_ratio(0.0)
        self.bias, self.tau, self.w_f, self.noise, self.rng = bias_rad, tau_s, w_f, noise, rng

    def velocities(self) -> tuple[float, float]:
        r = (self.phi - PHI_AT_ZERO) / SLOPE
        if self.noise:
            r += self.noise * self.rng.standard_normal()
        return self.w_f, r * self.w_f

    def advance(self, phi_cmd: float) -> None:
        self.phi += DT / self.tau * (phi_cmd + self.bias - self.phi)


def run_loop(fb: RatioFeedback | None, plant: SpherePlant, phi_des: float, n: int, trace=None) -> None:
    for _ in range(n):
        w_f, w_l = plant.velocities()
        u = 0.0 if fb is None else fb.step(phi_des, phi_of_ratio, w_f, w_l)
        if trace is not None:
            trace.append(u)
        plant.advance(phi_des + u)


def test_integral_removes_the_static_error_the_feed_forward_leaves(rng):
    phi_des = phi_of_ratio(0.5)
    bias = 0.004  # rad: 0.05 in the plant's ratio
    ff = SpherePlant(bias)
    run_loop(None, ff, phi_des, 1000)
    assert ff.phi - phi_des == pytest.approx(bias, rel=1e-3)  # feed-forward alone: the error stays
    params = RatioFeedbackParams.design(100.0)
    fb = RatioFeedback(params, DT)
    plant = SpherePlant(bias, noise=0.003, rng=rng)
    run_loop(fb, plant, phi_des, 1000)  # 1 s = 10 time constants 1/K_i
    assert abs(plant.phi - phi_des) < 0.02 * bias
    assert fb.integral_rad == pytest.approx(-bias, rel=0.05)


def test_clamping_anti_windup_keeps_the_integral_at_the_limit_and_recovers_at_once():
    limit = 0.003
    params = RatioFeedbackParams(integral_gain_per_s=10.0, correction_limit_rad=limit)
    fb = RatioFeedback(params, DT)
    plant = SpherePlant(bias_rad=2.5 * limit)  # more error than the feedback may correct
    trace: list[float] = []
    phi_des = phi_of_ratio(0.0)
    run_loop(fb, plant, phi_des, 2000, trace)
    assert max(abs(u) for u in trace) <= limit
    assert fb.integral_rad == -limit  # clamped, not wound up to K_i·∫e
    # the bias goes away: with clamping the error is gone within a few 1/K_i; a wound-up integral
    # (2 s of 1.5·limit error at K_i = 10 would be 30·limit) would hold the sphere off for ≈3 s
    plant.bias = 0.0
    run_loop(fb, plant, phi_des, 500)
    assert abs(plant.phi - phi_des) < 0.01 * limit


def test_no_integration_while_the_output_is_saturated_in_the_direction_of_the_error():
    params = RatioFeedbackParams(integral_gain_per_s=10.0, proportional_gain=1.0, correction_limit_rad=0.01)
    fb = RatioFeedback(params, DT)
    phi_des = phi_of_ratio(0.0)
    w_l = 20.0 * ((phi_des - 0.02) - PHI_AT_ZERO) / SLOPE  # measured 0.02 rad short: K_p·e = 2·limit
    outs = [fb.step(phi_des, phi_of_ratio, 20.0, w_l) for _ in range(100)]
    assert outs == [0.01] * 100 and fb.integral_rad == 0.0


def test_below_the_minimum_flywheel_speed_the_integral_is_held_and_does_not_act():
    params = RatioFeedbackParams(integral_gain_per_s=10.0, proportional_gain=0.5, min_flywheel_speed_rad_per_s=5.0)
    fb = RatioFeedback(params, DT)
    phi_des = phi_of_ratio(1.0)
    for _ in range(200):  # learn with a 0.01 rad error at 20 rad/s
        fb.step(phi_des, phi_of_ratio, 20.0, 20.0 * ((phi_des - 0.01) - PHI_AT_ZERO) / SLOPE)
    learnt = fb.integral_rad
    assert learnt > 0.0 and fb.acting
    # flywheel at 4.9 rad/s, a very different (unmeasurable) error: output = the held integral
    for w_f, w_l in ((4.9, -30.0), (-4.9, 30.0), (math.nan, 1.0), (20.0, math.inf), (0.0, 0.0)):
        assert fb.step(phi_des, phi_of_ratio, w_f, w_l) == learnt
        assert fb.integral_rad == learnt and not fb.acting
    # the set-point row may switch it off (the target's FLAG_RATIO_FEEDBACK): hold as well
    assert fb.step(phi_des, phi_of_ratio, 20.0, -30.0, active=False) == learnt
    # back above the minimum: it acts and integrates again
    fb.step(phi_des, phi_of_ratio, 5.0, 5.0 * ((phi_des - 0.01) - PHI_AT_ZERO) / SLOPE)
    assert fb.acting and fb.integral_rad > learnt


def test_ratio_controller_without_feedback_or_velocities_is_unchanged():
    ratio_map, m2s = RatioMap(), MotorToSphere()
    p = RatioControllerParams.design(reflected_inertia_at_motor_kg_m2=2e-5, motor_torque_limit_Nm=0.5)
    plain = RatioController(p, ratio_map, m2s, DT)
    held = RatioController(p, ratio_map, m2s, DT, feedback=RatioFeedbackParams.design(100.0))
    for k in range(300):
        r = 0.5 * math.sin(0.01 * k)
        theta = 0.3 * math.sin(0.01 * k - 0.1)
        assert held.step_values(r, theta) == plain.step_values(r, theta)  # no velocities: holds at 0
    # with velocities the feedback acts on the desired sphere angle, before the hook
    fed = RatioController(p, ratio_map, m2s, DT, feedback=RatioFeedbackParams(integral_gain_per_s=10.0))
    out = [fed.step(0.0, 0.0, 20.0, 20.0 * 0.3) for _ in range(50)]  # measured r = 0.3 for r_des = 0
    assert out[-1].sphere_angle_desired_rad < float(ratio_map.sphere_angle_rad(0.0))
    assert out[-1].motor_angle_cmd_rad == pytest.approx(float(m2s.motor_angle_rad(out[-1].sphere_angle_desired_rad)))


@pytest.mark.parametrize("field, value", [("integral_gain_per_s", -1.0), ("proportional_gain", math.nan),
                                          ("correction_limit_rad", 0.0), ("min_flywheel_speed_rad_per_s", -2.0),
                                          ("reference_time_constant_s", math.inf)])
def test_bad_parameters_are_named(field, value):
    kwargs = {"integral_gain_per_s": 10.0, field: value}
    with pytest.raises(InvalidParameterError, match=field):
        RatioFeedbackParams(**kwargs)


def test_design_puts_the_crossover_a_decade_below_the_ratio_loop():
    """Phase margin of L(s) = K_i/s · 1/(1 + s/ω_b) · 1/(1 + s/ω_e) at the designed gains."""
    p = RatioFeedbackParams.design(100.0)
    w = np.logspace(-1, 3, 20001)
    L = p.integral_gain_per_s / (1j * w) / (1 + 1j * w / 100.0) / (1 + 1j * w / 125.0)
    wc = w[np.argmin(np.abs(np.abs(L) - 1.0))]
    margin_deg = 180.0 + np.degrees(np.angle(L[np.argmin(np.abs(np.abs(L) - 1.0))]))
    assert 8.0 < wc < 10.5 and margin_deg > 75.0


#: Inside the compensator's identified motor range (≈ −57…34 rad here): beyond it the compensator
#: clamps its command and no correction before it reaches the sphere (the feedback then holds).
STAIRCASE_SHORT = {"ratio_min": -1.5, "ratio_max": 1.0, "min_hold_s": 1.0, "max_hold_s": 2.5, "init_time_s": 3.0}


@pytest.fixture(scope="module")
def fitted_compensator():
    """A classical PI compensator from a short minor-loops run (encoder data only, as in
    tests/test_control_compensation.py)."""
    from dhcvt import hysteresis
    from dhcvt.acquisition.plans import drive_plan, make_plan
    from dhcvt.acquisition.rig_params import load_rig_params
    from dhcvt.acquisition.sim import SimRig
    from dhcvt.ident.encoder import counts_to_angle_rad

    params = load_rig_params("as-built")
    plan = make_plan("minor-loops", init_time_s=2.0, centres=(0.0,), amplitudes=(2.0, 1.0, 0.5),
                     forc_count=0, rate_per_s=0.5, flywheel_speed_rad_per_s=20.0)
    log = drive_plan(SimRig(params, seed=2), plan)
    log = log[(log.t_s > 2.5) & (np.abs(log.flywheel_velocity_est_rad_per_s) > 10.0)]
    spec = params.encoders["motor"]
    motor_rad = counts_to_angle_rad(log.motor_counts.to_numpy(), spec.counts_per_rev, spec.counter_bits)
    sphere_rad = params.ratio_map.sphere_angle_rad(log.ratio_measured.to_numpy())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = hysteresis.PrandtlIshlinskii(n_operators=12).fit(motor_rad[::5], sphere_rad[::5])
    return model.inverse()


def _staircase_metrics(tmp_path, name, compensator, **options):
    from dhcvt.acquisition.backends import make_rig
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.run_loop import run_plan
    from dhcvt.datasets.dataset import read_dataset
    from dhcvt.ident.validation_metrics import staircase_metrics

    rig = make_rig("sim", rig="as-built", seed=0)
    try:
        result = run_plan(rig, make_plan("staircase", compensator=compensator.compensator(), **STAIRCASE_SHORT,
                                         **options), tmp_path / name, progress=False, truth_channels=())
    finally:
        rig.close()
    assert result.status == "complete", result.reason
    return staircase_metrics(read_dataset(tmp_path / name))


@pytest.mark.slow
def test_staircase_feedback_halves_the_feed_forward_error_without_overshoot(tmp_path, fitted_compensator):
    ff = _staircase_metrics(tmp_path, "ff", fitted_compensator)
    fb = _staircase_metrics(tmp_path, "fb", fitted_compensator, ratio_feedback=True)
    assert fb["n_levels"] == ff["n_levels"] >= 10
    assert fb["ratio_error_rms"] <= 0.5 * ff["ratio_error_rms"], (fb["ratio_error_rms"], ff["ratio_error_rms"])
    assert fb["overshoot_max"] <= 0.05, fb["overshoots"]
    assert len(fb["overshoots"]) == fb["n_levels"] - 1


def test_feedback_holds_while_the_compensator_clamps():
    """Anti-windup at the end of the identified range: no integration after a clamped period."""

    class Clamping:
        clamped = False

        def step(self, phi: float) -> float:
            self.clamped = True
            return 10.0

        def reset(self, value: float | None = None) -> None:
            self.clamped = False

    p = RatioControllerParams.design(reflected_inertia_at_motor_kg_m2=2e-5, motor_torque_limit_Nm=0.5)
    ctl = RatioController(p, RatioMap(), MotorToSphere(), DT, compensator=Clamping(),
                          feedback=RatioFeedbackParams(integral_gain_per_s=10.0))
    ctl.reset(0.0)
    ctl.step(0.0, 0.0, 20.0, 20.0 * 0.3)  # first period integrates (nothing clamped before)
    learnt = ctl.feedback.integral_rad
    assert learnt < 0.0
    for _ in range(100):
        ctl.step(0.0, 0.0, 20.0, 20.0 * 0.3)
    assert ctl.feedback.integral_rad == learnt
