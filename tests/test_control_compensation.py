"""The hysteresis-compensator hook closes the report's gap (§6.2 rec. 1B) on the as-built rig.

End to end on the simulator, from encoder data only: a short ``minor-loops`` run, a classical PI
fit of sphere angle (from the measured ratio by the inverse of eq. 5.1) against motor angle, its
inverse plugged into the ratio controller of the ``cpa`` plan.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dhcvt import hysteresis
from dhcvt.acquisition.plans import drive_plan, make_plan, run_cpa
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import SimRig
from dhcvt.ident.encoder import counts_to_angle_rad


@pytest.mark.slow
def test_fitted_compensator_removes_zero_ratio_offset_as_built():
    params = load_rig_params("as-built")
    plan = make_plan(
        "minor-loops", init_time_s=2.0, centres=(0.0,), amplitudes=(1.5, 1.0, 0.5, 0.25),
        forc_count=0, rate_per_s=0.5, flywheel_speed_rad_per_s=20.0,
    )
    log = drive_plan(SimRig(params, seed=2), plan)
    log = log[(log.t_s > 2.5) & (np.abs(log.flywheel_velocity_est_rad_per_s) > 10.0)]
    spec = params.encoders["motor"]
    motor_rad = counts_to_angle_rad(log.motor_counts.to_numpy(), spec.counts_per_rev, spec.counter_bits)
    sphere_rad = params.ratio_map.sphere_angle_rad(log.ratio_measured.to_numpy())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = hysteresis.PrandtlIshlinskii(n_operators=12).fit(motor_rad[::5], sphere_rad[::5])
    assert model.score(motor_rad, sphere_rad) > 0.99

    _, bare = run_cpa(SimRig(params, seed=1), motion_time_s=1.0)
    _, compensated = run_cpa(SimRig(params, seed=1), compensator=model.inverse().compensator(), motion_time_s=1.0)
    # Without: the report's 0.3 (measured 0.26); with: near the commanded 0 (measured −0.004).
    assert 0.2 <= bare.zero_ratio_measured_ratio <= 0.4
    assert abs(compensated.zero_ratio_measured_ratio) < 0.05
    # The load no longer runs away while the flywheel is spun up (fig. 5.7): 56 rad → < 3 rad.
    assert abs(compensated.storage_load_travel_rad) < 3.0 < bare.storage_load_travel_rad
