"""The host's interlocks on the target's sample blocks, and a target's own trip, on the fake target.

The target trips end stops, overspeed and non-finite commands itself within the period (the
simulator's target: tests/test_runloop_sim.py, tests/test_target_control.py); the host checks
every block it receives (:class:`acquisition.interlocks.BlockInterlocks`). Either way the target,
then the rig, ends in its safe state before the dataset closes. Limits of the fake rig
(tests/test_runloop_fakes.py): motor torque 0.5 N·m, drive torque 1.0 N·m, frozen counter 0.5 s
at ≥ 0.8 of the torque limit.
"""

from __future__ import annotations

import math

import pytest
from test_runloop_fakes import ConstantPlan, FakeParams, FakeRig

from dhcvt.acquisition.interlocks import InterlockLimits
from dhcvt.acquisition.rig import RigCommand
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
    # safe state entered (the target's, then the rig's) while the dataset was still open
    assert rig.target_safe_reasons and rig.target_safe_reasons[0].startswith(f"interlock {interlock}")
    assert rig.safe_state_calls >= 1
    assert rig.meta_status_at_safe_state == "running"
    assert rig.commands[-1] == RigCommand(0.0, 0.0)


def test_a_target_trip_ends_the_run_at_the_tripping_period(tmp_path):
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"trip": 0.123}}, duration_s=1.0)
    _assert_tripped(rig, result, ds, "end_stop", ["fake end stop at period 123"])
    assert ds.data["t_s"].iloc[-1] == pytest.approx(0.123, abs=1e-9)  # up to and including it
    assert len(ds.data) == 124


def test_motor_torque_above_the_limit_trips(tmp_path):
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"motor_torque": 0.1}, "fault_value": 0.6},
                           duration_s=0.5)
    _assert_tripped(rig, result, ds, "torque_limit", ["motor torque 0.6 N·m above 0.5 N·m", "period 100"])
    # the block holding the offending period is not logged: the rows end before its block
    assert len(ds.data) == 100


def test_drive_torque_limit_trips(tmp_path):
    rig, result, ds = _run(tmp_path, duration_s=0.5, drive_torque_Nm=1.2)
    _assert_tripped(rig, result, ds, "torque_limit", ["drive torque 1.2 N·m above 1 N·m", "period 0"])
    assert len(ds.data) == 0


def test_a_missing_period_trips_the_watchdog(tmp_path):
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"skip_period": 0.07}}, duration_s=0.5)
    _assert_tripped(rig, result, ds, "watchdog", ["sample missing", "jumped from 69 to 71"])


def test_watchdog_motor_counter_frozen_while_commanded(tmp_path):
    # 0.45 N·m ≥ 0.8 · 0.5 N·m counts as "commanded to move"; the counter freezes at 0.1 s and
    # the watchdog allows 0.5 s, so it trips at ≈0.6 s (the rows end with the block before).
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"freeze_motor_counts": 0.1}, "motor_torque_Nm": 0.45},
                           duration_s=2.0)
    _assert_tripped(rig, result, ds, "watchdog", ["motor counter frozen"])
    assert 0.5 < ds.data["t_s"].iloc[-1] < 0.65


def test_watchdog_flywheel_counter_frozen_while_driven(tmp_path):
    # 0.9 N·m ≥ 0.8 · 1.0 N·m (the fake's drive torque limit); counter frozen from 0.2 s
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"freeze_flywheel_counts": 0.2}},
                           duration_s=2.0, drive_torque_Nm=0.9)
    _assert_tripped(rig, result, ds, "watchdog", ["flywheel counter frozen", "0.9000 N·m"])
    assert 0.6 < ds.data["t_s"].iloc[-1] < 0.75


def test_small_torque_with_frozen_counter_does_not_trip(tmp_path):
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"freeze_motor_counts": 0.0}, "motor_torque_Nm": 0.1},
                           duration_s=1.0)
    assert result.status == "complete", result.reason


def test_non_finite_torque_trips(tmp_path):
    rig, result, ds = _run(tmp_path, rig_kwargs={"faults": {"nan_torque": 0.05}}, duration_s=0.5)
    _assert_tripped(rig, result, ds, "non_finite", ["motor_torque_Nm = nan", "period 50"])


def test_non_finite_logged_value_trips(tmp_path):
    rig, result, ds = _run(tmp_path, duration_s=0.5, misbehave=(0.05, "nan_logged"))
    _assert_tripped(rig, result, ds, "non_finite", ["ratio_desired = inf", "period 50"])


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
