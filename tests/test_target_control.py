"""The control on the target: compiled step = plain-Python step, blocks, refusals, safe state.

The compiled per-period C step (``dhcvt.acquisition.target.cstep``) must equal the plain-Python
reference step (``dhcvt.acquisition.target.reference``, the host-side control classes driven by
set-points) on recorded inputs: the raw counters and set-points of a full CPA run (report table
5.1) with the hysteresis compensator and the input-motor friction feed-forward switched on.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dhcvt.acquisition.control.ratio_controller import CoulombViscousFeedForward
from dhcvt.acquisition.plan import RigInfo
from dhcvt.acquisition.plans import make_plan
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import SimRig
from dhcvt.acquisition.target.blocks import (
    DRIVE_TORQUE,
    MODE_HOLD,
    MODE_RATIO,
    SAMPLE_DTYPE,
    SETPOINT_DTYPE,
    STATUS_HOLD_FILL,
    STATUS_SAFE,
    BlockError,
    setpoint_block,
)
from dhcvt.acquisition.target.executor import TargetDocuments, TargetExecutor
from dhcvt.acquisition.target.reference import run_recorded
from dhcvt.acquisition.target.sim_target import SimTarget, run_recorded_compiled
from dhcvt.hysteresis.inverse import BracketingInverse, InversePrandtlIshlinskii
from dhcvt.hysteresis.parameters import PIParameters
from dhcvt.ident.kinematics import RatioMap

PARAMS = load_rig_params("as-built")
PHI0 = float(RatioMap().sphere_angle_rad(0.0))


def _forward() -> PIParameters:
    """A small motor angle ↦ sphere angle PI model written for the test: gain 1/201.57 split
    over play operators of 0, 2 and 6 rad (a backlash-like lag), offset at r = 0."""
    total = 1.0 / 201.57
    return PIParameters(thresholds=(0.0, 2.0, 6.0), weights=(0.5 * total, 0.3 * total, 0.2 * total), offset=PHI0)


def _compensator(kind: str):
    fwd = _forward()
    if kind == "analytic":
        return InversePrandtlIshlinskii.from_forward(fwd, (-130.0, 60.0)).compensator(initial_input=0.0)
    return BracketingInverse.from_forward(fwd, (-130.0, 60.0)).compensator(initial_input=0.0)


def _cpa_plan(compensator, motion_time_s: float = 8.0, **options):
    return make_plan(
        "cpa", motion_time_s=motion_time_s, compensator=compensator, **options,
        input_friction=CoulombViscousFeedForward(0.25, 0.002, fraction=0.9),
        output_friction=CoulombViscousFeedForward(0.01, 0.0001),
    )


def _run_on_target(plan, target: SimTarget, block: int = 250):
    docs = plan.begin(RigInfo(PARAMS.control_period_s, PARAMS.encoders, PARAMS))
    target.configure(docs)
    sps, outs = [], []
    first = 0
    while first <= plan.end_period:
        n = min(block, plan.end_period - first + 1)
        sp = plan.setpoints(first, n)
        out = target.run_block(sp)
        plan.observe(out)
        sps.append(sp)
        outs.append(out)
        first += out.shape[0]
    return docs, np.concatenate(sps), np.concatenate(outs)


@pytest.mark.parametrize("kind", ["analytic", "bracketing"])
def test_compiled_step_equals_python_step_on_a_recorded_cpa_run(kind):
    plan = _cpa_plan(_compensator(kind))
    docs, sp, out = _run_on_target(plan, SimTarget(SimRig(PARAMS, seed=3)))
    assert out.shape[0] == plan.end_period + 1 == 18001  # 10 s of table 5.1 + 8 s motion, t = 0 included
    # the run exercised every layer: drill, motion chain, compensator, friction feed-forward
    assert set(np.unique(out["phase_index"])) == {0, 1, 2, 3}
    motion = out["phase_index"] == 3
    assert np.any(out["servo_torque_Nm"][motion] != 0.0) and np.any(out["drive_torque_Nm"][motion] > 0.0)
    counts = np.stack([out["flywheel_counts"], out["load_counts"], out["motor_counts"]], axis=1)
    ref = run_recorded(docs, sp, counts)
    comp = run_recorded_compiled(docs, sp, counts)
    for name in SAMPLE_DTYPE.names:
        if name.startswith("truth_"):
            continue
        a, b = ref[name], comp[name]
        if a.dtype.kind == "f":
            scale = np.maximum(np.abs(a), 1e-300)
            rel = np.max(np.abs(a - b) / scale)
            assert rel <= 1e-12, (name, rel)
        else:
            assert np.array_equal(a, b), name
        # and the in-process run (physics + compiled step in one call) commanded the same
        assert np.allclose(out[name], b, rtol=1e-12, atol=0.0), name


def _assert_same_samples(ref, comp, rtol):
    for name in SAMPLE_DTYPE.names:
        if name.startswith("truth_"):
            continue
        a, b = ref[name], comp[name]
        if a.dtype.kind == "f":
            rel = np.abs(a - b) / np.maximum(np.abs(a), 1e-300)
            rel[(a == 0.0) & (b == 0.0)] = 0.0
            assert rel.max() <= rtol, (name, rel.max(), int(rel.argmax()))
        else:
            assert np.array_equal(a, b), name


@pytest.mark.parametrize("kind", ["analytic", None])
def test_compiled_step_equals_python_step_with_the_ratio_feedback_on(kind):
    """Report §6.2 rec. 1: the PI on the measured ratio, in both steps, on a recorded CPA run."""
    plan = _cpa_plan(None if kind is None else _compensator(kind), motion_time_s=2.0, ratio_feedback=True)
    docs, sp, out = _run_on_target(plan, SimTarget(SimRig(PARAMS, seed=4)))
    assert docs.control["ratio_feedback"]["integral_gain_per_s"] > 0.0
    counts = np.stack([out["flywheel_counts"], out["load_counts"], out["motor_counts"]], axis=1)
    ref = run_recorded(docs, sp, counts)
    comp = run_recorded_compiled(docs, sp, counts)
    # 1e-9, not 1e-12: the feedback's own arctan (Φ of the measured ratio) differs between numpy
    # and libm in the last bit, and the integral sums those differences (as the C test allows)
    _assert_same_samples(ref, comp, 1e-9)
    np.testing.assert_allclose(out["motor_angle_cmd_rad"], comp["motor_angle_cmd_rad"], rtol=1e-9, atol=0.0)
    # the feedback acted: the same counters without it give other commands once the flywheel
    # turns (spin-up, phase 2), and the same ones while it is at rest (phases 0-1: hold at 0)
    control = dict(docs.control)
    control["ratio_feedback"] = None
    plain = run_recorded(TargetDocuments(control, docs.compensator, docs.friction, docs.objects), sp, counts)
    spin = out["phase_index"] == 2
    rest = (out["phase_index"] <= 1) & (np.abs(out["flywheel_velocity_est_rad_per_s"]) < 1.0)
    assert rest.sum() > 1000 and np.array_equal(plain["motor_angle_cmd_rad"][rest], ref["motor_angle_cmd_rad"][rest])
    assert np.max(np.abs(plain["motor_angle_cmd_rad"][spin] - ref["motor_angle_cmd_rad"][spin])) > 1e-3


class _ForeignCompensator:
    """A compensator the compiler does not know (any object with the hook's shape)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.calls = 0

    def step(self, desired_sphere_angle_rad: float) -> float:
        self.calls += 1
        return self.inner.step(desired_sphere_angle_rad)

    def reset(self, input_value: float | None = None) -> None:
        self.inner.reset(input_value)


def test_foreign_compensator_runs_the_python_step_with_the_same_results():
    foreign = _ForeignCompensator(_compensator("analytic"))
    t_ref = SimTarget(SimRig(PARAMS, seed=5))
    _, _, out_ref = _run_on_target(_cpa_plan(foreign, motion_time_s=1.0), t_ref, block=500)
    assert not t_ref.compiled and foreign.calls > 10000
    t_comp = SimTarget(SimRig(PARAMS, seed=5))
    _, _, out_comp = _run_on_target(_cpa_plan(_compensator("analytic"), motion_time_s=1.0), t_comp, block=500)
    assert t_comp.compiled
    for name in ("motor_torque_Nm", "drive_torque_Nm", "motor_angle_cmd_rad", "motor_counts", "load_counts",
                 "truth_sphere_angle_rad"):
        np.testing.assert_allclose(out_ref[name], out_comp[name], rtol=1e-12, atol=0.0, err_msg=name)


def test_torque_abstraction_in_the_samples_follows_eq_4_2():
    """Independent check on the target's output: Δr/dt = clamp(τ(r² + I_f/I_l)/(I_f ω_f)) (eq. 4.2)."""
    plan = _cpa_plan(None, motion_time_s=4.0)
    _, _, out = _run_on_target(plan, SimTarget(SimRig(PARAMS, seed=2)))
    i_f = PARAMS.drive_train.flywheel_inertia_kg_m2
    i_l = PARAMS.drive_train.load_inertia_kg_m2
    dt = PARAMS.control_period_s
    m = np.nonzero(out["phase_index"] == 3)[0][1:]
    r_prev = out["ratio_desired"][m - 1]
    tau = out["servo_torque_Nm"][m]
    w = out["flywheel_velocity_est_rad_per_s"][m]
    fast = np.abs(w) >= 2.0
    expected = r_prev + np.clip(tau * (r_prev**2 + i_f / i_l) / (i_f * np.where(fast, w, 1.0)), -2.0, 2.0) * dt
    expected = np.where(fast, np.clip(expected, -3.5, 3.5), r_prev)
    assert fast.sum() > 500 and (~fast).sum() > 100  # both regimes: actuating, then the flywheel stopped
    np.testing.assert_allclose(out["ratio_desired"][m], expected, rtol=0, atol=1e-12)


def _configured_target(seed: int = 0) -> SimTarget:
    plan = make_plan("ratio-test")
    target = SimTarget(SimRig(PARAMS, seed=seed))
    target.configure(plan.begin(RigInfo(PARAMS.control_period_s, PARAMS.encoders, PARAMS)))
    return target


def test_executor_interface_and_block_layouts():
    target = _configured_target()
    assert isinstance(target, TargetExecutor)
    assert target.next_period == 0 and target.fault is None
    out = target.run_block(setpoint_block(0, 20))
    assert out.dtype == SAMPLE_DTYPE and out["period"].tolist() == list(range(20))
    assert target.next_period == 20
    assert SETPOINT_DTYPE.itemsize == 80  # packed: the block is its own wire layout


@pytest.mark.parametrize("first, what", [(5, "late"), (30, "early")])
def test_late_or_early_block_is_refused_and_not_applied(first, what):
    target = _configured_target()
    target.run_block(setpoint_block(0, 10))
    rig_time = target.rig.t_s
    with pytest.raises(BlockError, match=f"set-point block is {what}: it starts at period {first}, the target's next period is 10"):
        target.run_block(setpoint_block(first, 10))
    assert target.next_period == 10 and target.rig.t_s == rig_time


def test_invalid_setpoints_and_documents_are_refused():
    target = _configured_target()
    bad = setpoint_block(0, 5)
    bad["ratio_ref"][2] = np.nan
    with pytest.raises(BlockError, match="ratio_ref holds a non-finite value"):
        target.run_block(bad)
    bad = setpoint_block(0, 5)
    bad["control_mode"][1] = 7
    with pytest.raises(BlockError, match="control_mode must be in 0..3"):
        target.run_block(bad)
    with pytest.raises(BlockError, match="expected a 1-d array of SETPOINT_DTYPE"):
        target.run_block(np.zeros(5))
    with pytest.raises(BlockError, match="expected format 'dhcvt-target-control' version 1"):
        TargetDocuments({"format": "other", "version": 1, "period_s": 0.001})
    with pytest.raises(BlockError, match="period_s must be finite and > 0"):
        TargetDocuments({"format": "dhcvt-target-control", "version": 1, "period_s": -1})
    assert target.next_period == 0


def test_end_stop_on_the_target_puts_it_in_its_safe_state():
    target = _configured_target()
    sp = setpoint_block(0, 8000)
    sp["control_mode"] = MODE_RATIO
    sp["ratio_ref"] = np.minimum(np.arange(8000) * 1e-3, 3.49)  # towards the upper stop
    sp["drive_mode"] = DRIVE_TORQUE
    sp["drive_torque_Nm"] = 0.2
    # an end stop at 55° (the target's own interlock, from the control document)
    docs = target._documents
    control = dict(docs.control)
    control["interlocks"] = dict(control["interlocks"], sphere_angle_max_rad=math.radians(55.0))
    target.configure(TargetDocuments(control, docs.compensator, docs.friction, docs.objects))
    out = target.run_block(sp)
    assert 0 < out.shape[0] < 8000  # the block ended at the tripping period
    assert target.fault.startswith("interlock end_stop: estimated sphere angle 55.0")
    assert "upper end stop 55.00°" in target.fault
    with pytest.raises(BlockError, match="safe state"):
        target.run_block(setpoint_block(target.next_period, 10))
    hold = target.run_hold(300)
    assert np.all(hold["status"] & STATUS_SAFE) and np.all(hold["status"] & STATUS_HOLD_FILL)
    assert np.all(hold["drive_torque_Nm"] == 0.0) and np.all(hold["control_mode"] == MODE_HOLD)
    bound = docs.control["interlocks"]["safe_motor_torque_limit_Nm"]
    assert np.all(np.abs(hold["motor_torque_Nm"]) <= bound)
    # the motor holds the angle it had at the trip
    held = hold["motor_angle_rad"][-100:]
    assert np.ptp(held) < 0.05 and abs(held.mean() - out["motor_angle_rad"][-1]) < 0.05


def test_enter_safe_state_by_request_keeps_drive_off():
    target = _configured_target()
    sp = setpoint_block(0, 200)
    sp["drive_mode"] = DRIVE_TORQUE
    sp["drive_torque_Nm"] = 0.3
    assert np.all(target.run_block(sp)["drive_torque_Nm"] == 0.3)
    target.enter_safe_state("host gone: no block for 100 ms")
    assert target.fault == "host gone: no block for 100 ms"
    hold = target.run_hold(100)
    assert np.all(hold["drive_torque_Nm"] == 0.0) and np.all(hold["status"] & STATUS_SAFE)
    assert hold["truth_drive_torque_applied_Nm"][-1] == 0.0


@pytest.mark.parametrize("kind", ["analytic", "bracketing"])
def test_the_documents_alone_reproduce_the_run(kind):
    """What a remote target gets is the JSON documents, not the host's objects: a target
    configured from ``to_dict()`` of them runs the same CPA, bit for bit."""
    plan = _cpa_plan(_compensator(kind), motion_time_s=2.0)
    docs, sp, out = _run_on_target(plan, SimTarget(SimRig(PARAMS, seed=8)), block=1000)
    plain = TargetDocuments.from_dict(docs.to_dict())
    assert plain.compensator is not None and plain.friction is not None and not plain.objects
    target = SimTarget(SimRig(PARAMS, seed=8))
    target.configure(plain)
    assert target.compiled
    again = target.run_block(sp)
    for name in SAMPLE_DTYPE.names:
        assert np.array_equal(again[name], out[name], equal_nan=True), name


@pytest.mark.parametrize("force_reference", [False, True])
def test_sim_target_passes_the_executor_conformance_checks(force_reference):
    from dhcvt.acquisition.target.conformance import check_executor

    plan = make_plan("ratio-test")
    docs = plan.begin(RigInfo(PARAMS.control_period_s, PARAMS.encoders, PARAMS))
    check_executor(lambda: SimTarget(PARAMS, seed=2, force_reference=force_reference), docs,
                   reference=lambda: SimTarget(PARAMS, seed=2))


def test_conformance_checks_catch_a_target_that_applies_late_blocks():
    from dhcvt.acquisition.target.conformance import check_executor

    class Careless(SimTarget):
        def run_block(self, setpoints):  # re-bases any block onto its next period: applies late ones
            setpoints = setpoints.copy()
            setpoints["period"] = np.arange(self.next_period, self.next_period + setpoints.shape[0])
            return super().run_block(setpoints)

    docs = make_plan("ratio-test").begin(RigInfo(PARAMS.control_period_s, PARAMS.encoders, PARAMS))
    with pytest.raises(AssertionError, match="late set-point block must be refused"):
        check_executor(lambda: Careless(PARAMS, seed=2), docs)


def test_wrapping_16_bit_counters_and_the_other_rig_give_the_same_step_in_both():
    """Counters that wrap many times in a run (16 bits; the flywheel's 36 rad/s is 2.5 wraps per s
    at 4096 counts/rev) and the as-simulated rig: compiled step = Python step."""
    import dataclasses

    from dhcvt.acquisition.rig import EncoderSpec

    base = load_rig_params("as-simulated")
    params = dataclasses.replace(base, encoders={"flywheel": EncoderSpec(4096, 16), "load": EncoderSpec(2000, 16),
                                                 "motor": EncoderSpec(1024, 16)})
    plan = make_plan("cpa", motion_time_s=3.0, compensator=_compensator("analytic"))
    rig = SimRig(params, seed=9)
    target = SimTarget(rig)
    docs = plan.begin(RigInfo(params.control_period_s, params.encoders, params))
    target.configure(docs)
    sp = plan.setpoints(0, plan.end_period + 1)
    out = target.run_block(sp)
    flywheel = out["flywheel_counts"]
    assert flywheel.max() < 2**16 and np.sum(np.diff(flywheel) < -2**15) >= 10  # it wrapped, often
    counts = np.stack([out["flywheel_counts"], out["load_counts"], out["motor_counts"]], axis=1)
    ref = run_recorded(docs, sp, counts)
    # 1e-9 relative, the software-in-the-loop requirement: the Python step's numpy functions may
    # take the CPU's vector paths (AVX-512 on some machines), which differ from the C library's by
    # an ulp or two, and the ratio loop carries such a difference on (seen: 2e-12 in one sample).
    for name in ("motor_torque_Nm", "drive_torque_Nm", "motor_angle_cmd_rad", "flywheel_velocity_est_rad_per_s",
                 "ratio_desired", "servo_torque_Nm", "load_angle_from_start_rad"):
        np.testing.assert_allclose(out[name], ref[name], rtol=1e-9, atol=0.0, err_msg=name)
    # the unwrapped flywheel angle the target used grows with the turns, not with the counter
    assert out["flywheel_velocity_est_rad_per_s"].max() > 30.0
