"""Plan registry and the Plan protocol contract, for every plan."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dhcvt.acquisition.plan import Plan, StreamPlan
from dhcvt.acquisition.plans import (
    BASE_COLUMNS,
    PLAN_NAMES,
    UnknownPlanError,
    UnknownPlanOptionError,
    drive_plan,
    make_plan,
    plan_options,
    plan_summary,
)
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import SimRig
from dhcvt.hysteresis.errors import InvalidParameterError

ISSUE_4_NAMES = ("ratio-test", "sweep", "staircase", "minor-loops", "spin-down", "friction-sweep", "cpa")

#: Short variants of each plan (a few simulated seconds) for the contract checks.
SHORT_OPTIONS = {
    "ratio-test": dict(init_time_s=0.3, step_ratios=(0.5,), hold_s=0.3, ramp_rates_per_s=(4.0,), ramp_ratio_min=-0.5, ramp_ratio_max=0.5),
    "sweep": dict(init_time_s=0.5, ratio_min=-0.5, ratio_max=0.5, rate_per_s=1.0, settle_s=0.2, flywheel_speed_rad_per_s=10.0),
    "staircase": dict(ratio_min=-0.5, ratio_max=0.5, init_time_s=0.5, min_hold_s=0.2, max_hold_s=0.4, settle_window_s=0.1, transition_rate_per_s=2.0, flywheel_speed_rad_per_s=10.0),
    "minor-loops": dict(init_time_s=0.5, centres=(0.0,), amplitudes=(0.4, 0.2), forc_count=1, rate_per_s=2.0, settle_s=0.1, flywheel_speed_rad_per_s=10.0),
    "spin-down": dict(speeds_rad_per_s=(8.0,), init_time_s=0.3, ratio_settle_s=0.2, spin_up_timeout_s=1.0, coast_timeout_s=1.5, rest_s=0.1),
    "friction-sweep": dict(velocities_rad_per_s=(40.0,), ratio_low=-0.3, ratio_high=0.3, init_time_s=0.5, dwell_s=0.2),
    "cpa": dict(init_time_s=0.4, spin_up_start_s=0.6, motion_start_s=1.5, motion_time_s=1.0, flywheel_speed_rad_per_s=15.0),
}


def test_plan_names_are_the_seven_of_issue_4():
    assert PLAN_NAMES == ISSUE_4_NAMES
    for name in PLAN_NAMES:
        assert plan_summary(name)  # a docstring line for --help


def test_unknown_plan_lists_known_names():
    with pytest.raises(UnknownPlanError) as info:
        make_plan("cpaa")
    assert "'cpaa'" in str(info.value) and all(n in str(info.value) for n in PLAN_NAMES)
    assert isinstance(info.value, ValueError)


def test_unknown_option_is_type_error_listing_valid_options():
    with pytest.raises(UnknownPlanOptionError) as info:
        make_plan("spin-down", speed_rad_per_s="30")
    assert isinstance(info.value, TypeError) and isinstance(info.value, ValueError)
    assert "speed_rad_per_s" in str(info.value) and "speeds_rad_per_s" in str(info.value)


def test_string_options_are_converted_and_bad_values_named():
    p = make_plan("friction-sweep", velocities_rad_per_s="5, 10", gravity_feedforward="true", dwell_s="0.5")
    assert p.options.velocities_rad_per_s == (5.0, 10.0)
    assert p.options.gravity_feedforward is True and p.options.dwell_s == 0.5
    with pytest.raises(InvalidParameterError, match="dwell_s"):
        make_plan("friction-sweep", dwell_s="soon")
    with pytest.raises(InvalidParameterError, match="ratios"):
        make_plan("spin-down", ratios="0,9")  # outside the ratio range
    with pytest.raises(InvalidParameterError, match="servo_tuning"):
        make_plan("cpa", servo_tuning="fast")


@pytest.mark.parametrize("name", ISSUE_4_NAMES)
def test_defaults_are_documented_and_json_serialisable(name):
    plan = make_plan(name)
    assert isinstance(plan, Plan)
    assert isinstance(plan, StreamPlan)  # every plan is also a set-point stream for the target
    assert plan.name == name
    params = plan.parameters()
    json.dumps(params, allow_nan=False)
    assert params == plan_options(name)
    assert math.isfinite(plan.duration_s()) and plan.duration_s() > 0
    cols = plan.command_columns()
    assert cols[: len(BASE_COLUMNS)] == BASE_COLUMNS
    for required in ("motor_angle_cmd_rad", "ratio_desired", "drive_torque_Nm", "motor_torque_Nm"):
        assert required in cols
    assert len(set(cols)) == len(cols)
    # Every option is documented in the options class docstring.
    doc = type(plan.options).__doc__
    for option in params:
        assert option in doc, f"{name}: option {option!r} not documented"


@pytest.mark.parametrize("name", ISSUE_4_NAMES)
def test_short_plan_runs_on_simrig(name):
    rig = SimRig(load_rig_params("as-built"), seed=5)
    plan = make_plan(name, **SHORT_OPTIONS[name])
    df = drive_plan(rig, plan)
    cols = list(plan.command_columns())
    assert list(df.columns[4 : 4 + len(cols)]) == cols
    values = df[cols].to_numpy(dtype=float)
    assert np.isfinite(values).all()
    # It ran to its end (done flag or duration) and no longer.
    assert df.t_s.iloc[-1] <= plan.duration_s() + 1e-9
    limit = rig.parameters.reconfiguration.motor_torque_limit_Nm
    assert np.abs(df.motor_torque_Nm).max() <= limit + 1e-12
    assert np.abs(df.drive_torque_Nm).max() <= rig.parameters.drive_torque_limit_Nm + 1e-12
    assert (df.ratio_desired >= -3.5).all() and (df.ratio_desired <= 3.5).all()
    # start() resets: a second run of the same plan object gives the same commands.
    rig2 = SimRig(load_rig_params("as-built"), seed=5)
    df2 = drive_plan(rig2, plan)
    np.testing.assert_array_equal(df[cols].to_numpy(), df2[cols].to_numpy())


def test_plan_through_run_loop_writes_a_valid_dataset(tmp_path):
    from dhcvt.acquisition.run_loop import run_plan
    from dhcvt.datasets.dataset import read_dataset

    rig = SimRig(load_rig_params("as-built"), seed=2)
    plan = make_plan("cpa", **SHORT_OPTIONS["cpa"])
    result = run_plan(rig, plan, tmp_path / "cpa", progress=False)
    assert result.status == "complete"
    ds = read_dataset(tmp_path / "cpa")
    for col in plan.command_columns():
        assert col in ds.data.columns
    assert ds.meta["experiment"]["name"] == "cpa"
