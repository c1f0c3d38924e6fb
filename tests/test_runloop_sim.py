"""Run loop end to end on the simulator (SimRig) with a real plan."""

from __future__ import annotations

import math

import pytest

from dhcvt.acquisition.backends import make_rig
from dhcvt.acquisition.interlocks import InterlockLimits
from dhcvt.acquisition.plans import make_plan
from dhcvt.acquisition.run_loop import run_plan
from dhcvt.datasets.dataset import read_dataset
from dhcvt.ident.kinematics import RatioMap


def test_end_stop_trip_on_simrig_leaves_the_rig_unpowered(tmp_path):
    """ratio-test drives the ratio up to 3.5 (φ ≈ 64.6°); an end stop at 55° must stop it."""
    rig = make_rig("sim", seed=1)
    limits = InterlockLimits.from_rig_params(rig.parameters, sphere_angle_max_rad=math.radians(55.0))
    result = run_plan(rig, make_plan("ratio-test"), tmp_path / "rt", progress=False, limits=limits)
    assert result.status == "aborted" and result.interlock == "end_stop"
    ds = read_dataset(tmp_path / "rt")
    assert "upper end stop 55.00°" in ds.reason
    # the trip happened where the nominal kinematics put 55°: ratio r(55°) by eq. 5.1
    r_55 = float(RatioMap().ratio(math.radians(55.0)))
    assert ds.data["ratio_desired"].max() >= r_55 - 0.5
    # safe state: after the trip neither actuator gets any torque, whatever time passes
    for _ in range(200):
        rig.advance()
    truth = rig.read().truth
    assert truth["motor_torque_applied_Nm"] == 0.0
    assert truth["drive_torque_applied_Nm"] == 0.0
    rig.close()


def test_make_rig_rejects_unknown_backend():
    with pytest.raises(ValueError, match="backend 'hardware' unknown; expected one of \\['sim', 'remote'\\]"):
        make_rig("hardware")
