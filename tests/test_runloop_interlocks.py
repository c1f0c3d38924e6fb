"""Each interlock trips on a fake rig; the rig ends in its safe state before the dataset closes.

Limits of the fake rig (tests/test_runloop_fakes.py): flywheel overspeed 100 rad/s, motor
torque 0.5 N·m, end stops 15°…65° of sphere angle through the nominal reduction 201.57
(ident.kinematics, appendix A.2), φ₀ = 49.92° at motor angle 0.
"""

from __future__ import annotations

import math

import pytest
from test_runloop_fakes import ConstantPlan, FakeParams, FakeRig

from dhcvt.acquisition.errors import InterlockTripped
from dhcvt.acquisition.interlocks import InterlockLimits, Interlocks
from dhcvt.acquisition.rig import EncoderSpec, RigCommand, RigSample
from dhcvt.acquisition.run_loop import run_plan
from dhcvt.datasets.dataset import read_dataset


def _run(tmp_path, rig_kwargs=None, **plan_kwargs):
    out = tmp_path / "run"
    rig = FakeRig(watch_dir=out, **(rig_kwargs or {}))
    plan = ConstantPlan(**plan_kwargs)
    result = run_plan(rig, plan, out, progress=False)
    return rig, result, read_dataset(out)


def _assert_tripped(rig, result, ds, interlock, words):
    assert result.status == "aborted"
    assert result.interlock == interlock
    assert ds.status == "aborted"
    assert ds.reason.startswith(f"interlock {interlock}:"), ds.reason
    for word in words:
        assert word in ds.reason, (word, ds.reason)
    # safe state entered, and entered while the dataset was still open (i.e. first)
    assert rig.safe_state_calls >= 1
    assert rig.meta_status_at_safe_state == "running"
    assert rig.commands[-1] == RigCommand(0.0, 0.0)


def test_end_stop_upper_trips(tmp_path):
    # 0.4 N·m → 200 rad/s motor → sphere +0.99 rad/s: leaves 65° (0.2635 rad above φ₀) after ≈0.27 s
    rig, result, ds = _run(tmp_path, duration_s=1.0, motor_torque_Nm=0.4)
    _assert_tripped(rig, result, ds, "end_stop", ["upper end stop", "65.00°"])
    t_trip = ds.data["t_s"].iloc[-1]
    assert 0.2 < t_trip < 0.35


def test_end_stop_lower_trips(tmp_path):
    rig, result, ds = _run(tmp_path, duration_s=1.0, motor_torque_Nm=-0.4)
    _assert_tripped(rig, result, ds, "end_stop", ["lower end stop", "15.00°"])


def test_end_stop_from_negative_start_counts(tmp_path):
    # motor starts just below the lower stop: counts wrap to 2**32 - n and must read as negative
    reduction = 35.0 * 28.22 / 4.9
    phi0 = math.atan((0 + (30.25 / 31.413) ** 2 * (1 + 28.15 / 7.925)) / (28.15 / 7.925))
    start = (math.radians(14.9) - phi0) * reduction
    rig, result, ds = _run(tmp_path, rig_kwargs={"motor_angle0_rad": start}, duration_s=0.2)
    _assert_tripped(rig, result, ds, "end_stop", ["lower end stop"])
    assert len(ds.data) == 0


def test_overspeed_trips(tmp_path):
    # 0.5 N·m on 0.01 kg·m² → 50 rad/s² from 90 rad/s: passes 100 rad/s after ≈0.2 s
    rig, result, ds = _run(tmp_path, rig_kwargs={"flywheel_speed0_rad_per_s": 90.0},
                           duration_s=1.0, drive_torque_Nm=0.5)
    _assert_tripped(rig, result, ds, "overspeed", ["flywheel speed", "100.00 rad/s"])
    assert 0.15 < ds.data["t_s"].iloc[-1] < 0.3


def test_no_false_overspeed_when_counter_wraps(tmp_path):
    # 16-bit flywheel counter (wraps every 2**16/2000 rev ≈ 206 rad) at 95 rad/s for 3 s
    rig, result, ds = _run(tmp_path, rig_kwargs={"flywheel_speed0_rad_per_s": 95.0, "flywheel_bits": 16},
                           duration_s=3.0)
    assert result.status == "complete", result.reason
    counts = ds.data["flywheel_counts"].to_numpy()
    assert (counts[1:] < counts[:-1]).any()  # the counter did wrap


def test_motor_torque_limit_trips(tmp_path):
    rig, result, ds = _run(tmp_path, duration_s=0.5, misbehave=(0.1, "motor_torque"), value=0.6)
    _assert_tripped(rig, result, ds, "torque_limit", ["0.6000 N·m", "limit 0.5000 N·m"])
    # the offending command never reached the rig
    assert all(abs(c.motor_torque_Nm) <= 0.5 for c in rig.commands)
    assert ds.data["t_s"].iloc[-1] == pytest.approx(0.099, abs=1e-9)


def test_watchdog_time_not_advancing(tmp_path):
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"freeze_time": 0.05}}, duration_s=0.5)
    _assert_tripped(rig, result, ds, "watchdog", ["time not advancing"])


def test_watchdog_sample_gap(tmp_path):
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"skip_time": 0.05}}, duration_s=0.5)
    _assert_tripped(rig, result, ds, "watchdog", ["sample missing", "jumped"])


def test_watchdog_sample_none(tmp_path):
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"none_sample": 0.05}}, duration_s=0.5)
    _assert_tripped(rig, result, ds, "watchdog", ["sample missing"])


def test_watchdog_truth_channel_disappears(tmp_path):
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"drop_truth_key": 0.05}}, duration_s=0.5)
    _assert_tripped(rig, result, ds, "watchdog", ["truth channel 'motor_angle_rad'"])


def test_watchdog_motor_counter_frozen_while_commanded(tmp_path):
    # 0.45 N·m ≥ 0.8 · 0.5 N·m counts as "commanded to move"; the counter freezes at 0.1 s and
    # the watchdog allows 0.5 s, so it trips at ≈0.6 s. (A frozen counter also freezes the
    # end-stop estimate: without the watchdog the motor would run into the stop unseen.)
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"freeze_motor_counts": 0.1}},
                           duration_s=2.0, motor_torque_Nm=0.45)
    _assert_tripped(rig, result, ds, "watchdog", ["motor counter frozen"])
    assert 0.55 < ds.data["t_s"].iloc[-1] < 0.65


def test_watchdog_flywheel_counter_frozen_while_driven(tmp_path):
    # 0.9 N·m ≥ 0.8 · 1.0 N·m (the fake's drive torque limit); counter frozen from 0.2 s
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"freeze_flywheel_counts": 0.2}},
                           duration_s=2.0, drive_torque_Nm=0.9)
    _assert_tripped(rig, result, ds, "watchdog", ["flywheel counter frozen", "0.9000 N·m"])
    assert 0.65 < ds.data["t_s"].iloc[-1] < 0.75


def test_drive_torque_limit_trips(tmp_path):
    rig, result, ds = _run(tmp_path, duration_s=0.5, drive_torque_Nm=1.2)
    _assert_tripped(rig, result, ds, "torque_limit", ["drive torque 1.2000 N·m", "limit 1.0000 N·m"])
    assert len(ds.data) == 0 and rig.commands == [RigCommand(0.0, 0.0)]


def test_small_torque_with_frozen_counter_does_not_trip(tmp_path):
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"freeze_motor_counts": 0.0}},
                           duration_s=1.0, motor_torque_Nm=0.1)
    assert result.status == "complete", result.reason


def test_non_finite_truth_trips(tmp_path):
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"nan_truth": 0.05}}, duration_s=0.5)
    _assert_tripped(rig, result, ds, "non_finite", ["truth value 'motor_angle_rad'", "nan"])


def test_non_finite_command_trips(tmp_path):
    rig, result, ds = _run(tmp_path, duration_s=0.5, misbehave=(0.05, "nan_torque"))
    _assert_tripped(rig, result, ds, "non_finite", ["motor_torque_Nm", "nan"])
    assert all(math.isfinite(c.motor_torque_Nm) for c in rig.commands)


def test_non_finite_logged_value_trips(tmp_path):
    rig, result, ds = _run(tmp_path, duration_s=0.5, misbehave=(0.05, "nan_logged"))
    _assert_tripped(rig, result, ds, "non_finite", ["'ratio_desired'", "inf"])


def test_limits_from_rig_params_and_overrides():
    limits = InterlockLimits.from_rig_params(FakeParams(), sphere_angle_max_rad=math.radians(60))
    assert limits.max_flywheel_speed_rad_per_s == 100.0
    assert limits.motor_torque_limit_Nm == 0.5
    assert limits.drive_torque_limit_Nm == 1.0
    assert limits.sphere_angle_max_rad == pytest.approx(math.radians(60))
    assert InterlockLimits.from_dict(limits.to_dict()) == limits


def test_limits_missing_key_names_it():
    class Params:
        max_flywheel_speed_rad_per_s = 50.0

    with pytest.raises(ValueError, match="reconfiguration.motor_torque_limit_Nm"):
        InterlockLimits.from_rig_params(Params())


@pytest.mark.parametrize(
    "field, value",
    [("motor_torque_limit_Nm", 0.0), ("max_flywheel_speed_rad_per_s", math.nan),
     ("sphere_angle_min_rad", 1.2), ("frozen_torque_fraction", 1.5), ("max_time_gap_periods", 1.0)],
)
def test_limits_validate(field, value):
    kwargs = {"motor_torque_limit_Nm": 0.5, "max_flywheel_speed_rad_per_s": 100.0, field: value}
    with pytest.raises(ValueError, match=field.split("_rad")[0] if field.startswith("sphere") else field):
        InterlockLimits(**kwargs)


def test_counts_outside_counter_range_trip():
    limits = InterlockLimits(motor_torque_limit_Nm=0.5, max_flywheel_speed_rad_per_s=100.0)
    enc = {n: EncoderSpec(2000, 16) for n in ("flywheel", "load", "motor")}
    checker = Interlocks(limits, enc, 0.001)
    with pytest.raises(InterlockTripped, match="outside the counter range"):
        checker.check_sample(RigSample(0.0, 1 << 16, 0, 0))
