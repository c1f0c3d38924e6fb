"""CPA plan: the tracking options (servo integral, motion-phase ratio bandwidth, ratio limit) and
the frame of the logged load reference (measured from the first sample, as
``ident.validation_metrics.cpa_metrics`` measures the load)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dhcvt.acquisition.control import RatioController, RatioControllerParams
from dhcvt.acquisition.plans import drive_plan, make_plan
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import SimRig
from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.ident.encoder import counts_to_angle_rad


@pytest.mark.parametrize(
    "option, value",
    [("servo_integral_time_s", 0.0), ("servo_integral_time_s", -1.0), ("motion_ratio_limit", 0.0),
     ("ratio_bandwidth_rad_per_s", 0.0), ("motion_ratio_bandwidth_rad_per_s", math.nan), ("ratio_beta", 1.0)],
)
def test_bad_issue_6_options_are_named(option, value):
    with pytest.raises(InvalidParameterError, match=option):
        make_plan("cpa", **{option: value})


def test_none_options_from_strings():
    plan = make_plan("cpa", servo_integral_time_s="none", motion_ratio_limit="0.5")
    assert plan.options.servo_integral_time_s is None
    assert plan.options.motion_ratio_limit == 0.5


def test_retune_keeps_integral_and_changes_gains():
    params = load_rig_params("as-built")
    c = RatioController.from_rig(params, 0.001)
    for _ in range(50):
        c.step(0.1, 0.0)
    integral = c._integral
    assert integral != 0.0
    faster = RatioControllerParams.from_rig(params, bandwidth_rad_per_s=150.0)
    c.retune(faster)
    assert c._integral == integral
    assert c.params is faster
    # Proportional gain scales with ω_c² (eq. 2.6): 1.5² = 2.25× the 100 rad/s design.
    assert faster.proportional_gain_Nm_per_rad == pytest.approx(
        2.25 * RatioControllerParams.from_rig(params).proportional_gain_Nm_per_rad)
    with pytest.raises(InvalidParameterError, match="retune"):
        c.retune({"proportional_gain_Nm_per_rad": 1.0})


def test_reference_is_logged_from_the_first_sample():
    # Seed 0 reads the load counter at -1 count first (read noise): the logged reference must
    # still start the motion at the load angle measured from that first sample.
    rig = SimRig(load_rig_params("as-built"), seed=0)
    plan = make_plan("cpa", init_time_s=0.2, spin_up_start_s=0.2, motion_start_s=0.3, motion_time_s=0.05,
                     flywheel_speed_rad_per_s=5.0)
    df = drive_plan(rig, plan)
    load = counts_to_angle_rad(df.load_counts.to_numpy(), 2000, 32)
    assert load[0] != 0.0  # the case that used to offset the logged error by one count
    rel = load - load[0]
    motion = np.nonzero(df.phase_index.to_numpy() == 3)[0]
    # At the first motion sample the profile is at 0: reference = load from the first sample.
    assert df.load_angle_ref_rad.iloc[motion[0]] == pytest.approx(rel[motion[0]], abs=1e-8)  # one count is 3.1e-3
    # Before the motion the logged reference is the load angle itself, in the same frame.
    before = df.phase_index.to_numpy() < 3
    assert np.allclose(df.load_angle_ref_rad.to_numpy()[before], rel[before], atol=1e-8)
