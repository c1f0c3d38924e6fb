"""The optimised ``ControlledPlan.step`` against the plain formulation, bit for bit.

``ControlledPlan.step`` (acquisition/plans/base.py) merges the three encoder updates
(:class:`acquisition.control.encoders.EncoderTriple`), uses the ratio controller's
tuple-returning ``step_values``/``track_values`` and evaluates ``duration_s()`` once. The
reference here is the straightforward version it replaced (three
:meth:`EncoderChannel.update` calls, ``RatioController.step``/``track`` returning
:class:`RatioControlOutput`, ``measured_ratio()``, ``duration_s()`` every period), and for
``staircase`` the settling window as a deque of (t, ratio) pairs with ``_settled`` evaluated
at each use. Both run on the same recorded rig samples; every command and logged value must
have the same bits (``float.hex``), so an expression reordered by the optimisation fails.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from dhcvt.acquisition.control import (
    EncoderChannel,
    FlywheelDrive,
    RatioController,
    RatioControlOutput,
)
from dhcvt.acquisition.control.encoders import EncoderTriple
from dhcvt.acquisition.plan import PlanStep, RigInfo
from dhcvt.acquisition.plans import make_plan
from dhcvt.acquisition.plans.base import ControlDecision
from dhcvt.acquisition.plans.staircase import StaircasePlan
from dhcvt.acquisition.rig import EncoderSpec, RigCommand
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import SimRig


class ReferenceRatioController(RatioController):
    """``RatioController.step``/``track`` as they were: one expression per line, min/max clamps."""

    def step(self, ratio_desired, motor_angle_rad):
        p = self.params
        r = min(max(float(ratio_desired), p.ratio_min), p.ratio_max)
        phi = float(self.ratio_map.sphere_angle_rad(r))
        cmd = self.motor_angle_command_rad(phi)
        return self.track(cmd, motor_angle_rad, sphere_angle_desired_rad=phi, ratio_desired=r)

    def track(self, motor_angle_cmd_rad, motor_angle_rad, *, sphere_angle_desired_rad=None, ratio_desired=None):
        p = self.params
        dt = self.dt_s
        cmd = float(motor_angle_cmd_rad)
        phi = (
            float(self.motor_to_sphere.sphere_angle_rad(cmd))
            if sphere_angle_desired_rad is None
            else float(sphere_angle_desired_rad)
        )
        if ratio_desired is None:
            ratio_desired = float(self.ratio_map.ratio(phi))
        if self._cmd_prev is not None:
            raw_velocity = (cmd - self._cmd_prev) / dt
            alpha = dt / (p.command_velocity_filter_s + dt)
            self._cmd_velocity += alpha * (raw_velocity - self._cmd_velocity)
        self._cmd_prev = cmd
        ff = 0.0
        if p.gravity_feedforward and self.gravity_residual is not None:
            ff += float(self.gravity_residual(phi))
        if p.coulomb_torque_Nm or p.viscous_Nm_s_per_rad:
            v = self._cmd_velocity
            ff += p.coulomb_torque_Nm * math.tanh(v / p.friction_smoothing_velocity_rad_per_s) + p.viscous_Nm_s_per_rad * v
        e = cmd - float(motor_angle_rad)
        if not self._started:
            self._e_prev = e
            self._v_prev = p.proportional_gain_Nm_per_rad * e
            self._started = True
        v_pd = self._b0 * e + self._b1 * self._e_prev - self._a1 * self._v_prev
        self._e_prev = e
        self._v_prev = v_pd
        limit = p.motor_torque_limit_Nm
        u = ff + v_pd + self._integral
        saturated = abs(u) > limit
        if math.isfinite(p.integral_time_constant_s) and not (saturated and v_pd * u > 0):
            self._integral += v_pd * dt / p.integral_time_constant_s
            self._integral = min(max(self._integral, -2.0 * limit), 2.0 * limit)
        u = min(max(u, -limit), limit)
        return RatioControlOutput(u, cmd, phi, float(ratio_desired), ff, saturated)


class ReferenceFlywheelDrive(FlywheelDrive):
    """``FlywheelDrive.torque_Nm`` as it was (min/max clamps, integral updated in place)."""

    def torque_Nm(self, target_velocity_rad_per_s, flywheel_velocity_rad_per_s):
        p = self.params
        target = float(target_velocity_rad_per_s)
        sign = 1.0 if target >= 0 else -1.0
        error = sign * (target - float(flywheel_velocity_rad_per_s))
        if abs(error) <= p.integration_band_fraction * abs(target):
            self._integral_Nm += p.gain_Nm_s_per_rad * error * self.dt_s / p.integral_time_s
        self._integral_Nm = min(max(self._integral_Nm, 0.0), p.torque_limit_Nm)
        u = p.gain_Nm_s_per_rad * error + self._integral_Nm
        return sign * min(max(u, 0.0), p.torque_limit_Nm)


def start_reference(plan, info) -> None:
    """Start ``plan`` and swap its controller and drill for the reference implementations."""
    plan.start(info)
    plan.controller.__class__ = ReferenceRatioController
    plan.drill.__class__ = ReferenceFlywheelDrive


def reference_step(plan, sample) -> PlanStep:
    """The plain ControlledPlan.step (as before the per-period optimisation)."""
    if plan._t0 is None:
        plan._t0 = float(sample.t_s)
    t = float(sample.t_s) - plan._t0
    plan.t_s = t
    plan.flywheel_angle_rad, plan.flywheel_velocity_rad_per_s = plan.channels["flywheel"].update(sample.flywheel_counts)
    plan.load_angle_rad, plan.load_velocity_rad_per_s = plan.channels["load"].update(sample.load_counts)
    plan.motor_angle_rad, plan.motor_velocity_rad_per_s = plan.channels["motor"].update(sample.motor_counts)
    if plan._first_step:
        plan.initial_load_angle_rad = plan.load_angle_rad
        plan.initial_flywheel_angle_rad = plan.flywheel_angle_rad
        plan.initial_motor_angle_rad = plan.motor_angle_rad
        rp = plan.rig_params
        plan.initial_ratio = float(rp.ratio_map.ratio(rp.motor_to_sphere.sphere_angle_rad(plan.motor_angle_rad)))
        plan.controller.reset(plan.motor_angle_rad)
        plan._first_step = False
    decision = plan.control(t)
    if decision.motor_angle_cmd_rad is not None:
        out = plan.controller.track(decision.motor_angle_cmd_rad, plan.motor_angle_rad)
    else:
        out = plan.controller.step(float(decision.ratio_desired), plan.motor_angle_rad)
    drive = min(max(float(decision.drive_torque_Nm), -plan.drive_torque_limit_Nm), plan.drive_torque_limit_Nm)
    logged = (
        out.motor_angle_cmd_rad,
        out.ratio_desired,
        drive,
        out.motor_torque_Nm,
        float(decision.phase_index),
        plan.measured_ratio(),
        plan.flywheel_velocity_rad_per_s,
        plan.load_velocity_rad_per_s,
    ) + tuple(float(x) for x in decision.extra)
    done = bool(decision.done) or t >= plan.duration_s() - 0.5 * plan.dt_s
    return PlanStep(RigCommand(motor_torque_Nm=out.motor_torque_Nm, drive_torque_Nm=drive), logged, done)


class ReferenceStaircase(StaircasePlan):
    """``staircase`` with its settling window as it was: (t, ratio) pairs, _settled per use."""

    def on_start(self) -> None:
        super().on_start()
        self._pairs = []

    def _settled(self, t_s: float) -> bool:
        o = self.options
        if not self._pairs or t_s - self._pairs[0][0] < o.settle_window_s - 1.5 * self.dt_s:
            return False
        values = [v for _, v in self._pairs]
        half = len(values) // 2
        first = sum(values[:half]) / half
        second = sum(values[half:]) / (len(values) - half)
        return abs(second - first) < o.settle_tolerance

    def control(self, t_s: float) -> ControlDecision:
        o = self.options
        drive = self.drill_torque_Nm(o.flywheel_speed_rad_per_s)
        if t_s < o.init_time_s:
            r = self.soft_init_ratio(t_s, o.init_time_s, self.levels[0])
            return ControlDecision(ratio_desired=r, drive_torque_Nm=drive, phase_index=0, extra=(0.0, 0.0))
        target = self.levels[self._level]
        if self._hold_start is None:
            dist = abs(target - self._from)
            elapsed = t_s - self._t_level
            if elapsed * o.transition_rate_per_s >= dist:
                self._hold_start = t_s
                self._pairs.clear()
                r = target
            else:
                r = self._from + math.copysign(elapsed * o.transition_rate_per_s, target - self._from)
                return ControlDecision(ratio_desired=r, drive_torque_Nm=drive, phase_index=1,
                                       extra=(float(self._level), 0.0))
        self._pairs.append((t_s, self.measured_ratio()))
        while self._pairs and t_s - self._pairs[0][0] > o.settle_window_s:
            self._pairs.pop(0)
        held = t_s - self._hold_start
        settled = held >= o.min_hold_s and self._settled(t_s)
        if settled or held >= o.max_hold_s:
            finished = self._level
            done = finished + 1 >= len(self.levels)
            if not done:
                self._from = target
                self._level += 1
                self._t_level = t_s
                self._hold_start = None
            return ControlDecision(ratio_desired=target, drive_torque_Nm=drive, phase_index=2,
                                   extra=(float(finished), 1.0 if settled else 0.0), done=done)
        steady_now = held >= o.settle_window_s and self._settled(t_s)
        return ControlDecision(ratio_desired=target, drive_torque_Nm=drive, phase_index=2,
                               extra=(float(self._level), 1.0 if steady_now else 0.0))


def _bits(step: PlanStep) -> tuple:
    c = step.command
    return (c.motor_torque_Nm.hex(), c.drive_torque_Nm.hex(), tuple(x.hex() for x in step.logged), step.done)


def _record(plan, periods: int):
    """Run ``plan`` closed loop on the simulator; the samples it saw and its steps."""
    rig = SimRig(load_rig_params("as-built"), seed=3)
    info = RigInfo(rig.control_period_s, rig.encoders, rig.parameters)
    plan.start(info)
    samples, steps = [], []
    for _ in range(periods):
        sample = rig.read()
        step = plan.step(sample)
        samples.append(sample)
        steps.append(step)
        if step.done:
            break
        rig.write(step.command)
        rig.advance()
    rig.close()
    return info, samples, steps


#: A compensator JSON in the repository (the hysteresis package's golden file).
GOLDEN = Path(__file__).resolve().parent / "golden"

CASES = [
    # (plan, options, periods): every plan's control path (ratio / motor-angle command), cpa
    # into its motion phase (t ≥ 10 s: servo, torque abstraction, retuned controller)
    ("cpa", {}, 10_600),
    ("cpa", {"input_friction": "COULOMB", "reconfiguration_friction": "0.02,0.001"}, 10_600),
    ("cpa", {"compensator": str(GOLDEN / "compensator_v1_pi.json")}, 10_600),
    ("staircase", {"compensator": str(GOLDEN / "compensator_v1_pi.json")}, 8_000),
    ("friction-sweep", {}, 2_500),
    ("spin-down", {}, 2_500),
    ("ratio-test", {}, 2_500),
    ("sweep", {}, 2_500),
    ("minor-loops", {}, 2_500),
]


@pytest.mark.parametrize("name, options, periods", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_fast_step_is_bit_identical_to_reference(name, options, periods):
    options = dict(options)
    if options.get("input_friction") == "COULOMB":
        from dhcvt.acquisition.control import CoulombViscousFeedForward

        options["input_friction"] = CoulombViscousFeedForward(0.01, 1e-4, 0.5)
    info, samples, fast = _record(make_plan(name, **options), periods)
    ref_plan = make_plan(name, **options)
    start_reference(ref_plan, info)
    ref = [reference_step(ref_plan, s) for s in samples]
    assert len(fast) == len(ref) > 1000
    mismatch = next((i for i, (a, b) in enumerate(zip(fast, ref, strict=True)) if _bits(a) != _bits(b)), None)
    assert mismatch is None, f"{name}: period {mismatch} differs: {_bits(fast[mismatch])} vs {_bits(ref[mismatch])}"
    if name == "cpa":  # the run reached the motion phase (phase_index 3)
        assert fast[-1].logged[4] == 3.0


def test_staircase_window_and_fast_step_bit_identical_to_reference():
    options = dict(ratio_min=-0.5, ratio_max=0.5, step=0.5, init_time_s=0.5, transition_rate_per_s=1.0,
                   min_hold_s=0.3, max_hold_s=0.8, settle_window_s=0.2, settle_tolerance=0.02)
    info, samples, fast = _record(make_plan("staircase", **options), 20_000)
    assert fast[-1].done  # the whole staircase, every level held or settled
    ref_plan = ReferenceStaircase(**options)
    start_reference(ref_plan, info)
    ref = [reference_step(ref_plan, s) for s in samples]
    assert [_bits(a) for a in fast] == [_bits(b) for b in ref]
    assert any(step.logged[-1] == 1.0 for step in fast)  # some level did settle (the window ran)


def test_encoder_triple_matches_three_channels_through_wraps(rng):
    specs = (EncoderSpec(2000, 12), EncoderSpec(4096, 16), EncoderSpec(1000, 8))
    channels = [EncoderChannel(s, 0.001) for s in specs]
    triple = EncoderTriple(*(EncoderChannel(s, 0.001) for s in specs))
    counts = [rng.integers(-3000, 3000), rng.integers(-3000, 3000), rng.integers(-100, 100)]
    for _ in range(3000):
        counts = [c + int(d) for c, d in zip(counts, rng.integers(-40, 41, size=3), strict=True)]
        raws = [c % (1 << s.counter_bits) for c, s in zip(counts, specs, strict=True)]
        expected = sum((ch.update(r) for ch, r in zip(channels, raws, strict=True)), ())
        got = triple.update(*raws)
        assert tuple(x.hex() for x in got) == tuple(x.hex() for x in expected)
    # the unwrapped angles follow the true counts (the 8-bit counter wrapped many times)
    assert got[4] == pytest.approx(2 * math.pi * counts[2] / 1000)
