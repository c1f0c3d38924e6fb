"""Closed loops on the simulator: ratio controller step, and the CPA run of report table 5.1.

Report references: §5.3 / eq. 5.2 (as built: 0 commanded, measured ratio 12/40 = 0.3, the load
moves while the flywheel is spun up, fig. 5.7; the 350 rpm drain in ≈1.5 s, fig. 5.5) and §4.7
(as simulated: motion for ≈25 s, the load tracking its profile).
"""

from __future__ import annotations

import numpy as np
import pytest

from dhcvt.acquisition.plans import drive_plan, make_plan, summarize_cpa
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import SimRig
from dhcvt.ident.encoder import counts_to_angle_rad

CPA_SPEED_RAD_PER_S = 350 * 2 * np.pi / 60  # report §5.3: 350 rpm ≈ 36.65 rad/s


def _at(df, t_s):
    return df.iloc[int((df.t_s - t_s).abs().argmin())]


def test_ratio_controller_tracks_small_step_on_simrig():
    # A ratio step of 0.1 (≈2.15 rad at the motor). The motor crosses the gearbox backlash and
    # must reach 90 % within 3/ω_c = 30 ms of the ≈100 rad/s design, overshoot < 20 %. It then
    # meets the flex arm and the stuck sphere frame (LuGre stiction), springs back to ≈70 % and
    # the integral creeps it in: within 5 % after 0.5 s, within 1 % at the end of the hold.
    rig = SimRig(load_rig_params("as-built"), seed=3)
    plan = make_plan("ratio-test", init_time_s=0.5, step_ratios=(0.1, 0.0), hold_s=1.0, ramp_rates_per_s=())
    df = drive_plan(rig, plan)
    cmd = df.motor_angle_cmd_rad.to_numpy()
    motor = df.truth_motor_angle_rad.to_numpy()
    k = int(np.argmax(np.abs(np.diff(cmd)) > 1.0)) + 1  # first period of the step
    step = cmd[k] - cmd[k - 1]
    assert step == pytest.approx(2.1537, abs=1e-3)  # 201.57·(φ(0.1) − φ(0)), eq. 5.1
    progress = (motor[k : k + 900] - motor[k - 1]) / step
    assert progress.max() < 1.2
    assert progress[:30].max() >= 0.9
    assert np.all(np.abs(progress[500:] - 1.0) < 0.05)
    assert abs(progress[-1] - 1.0) < 0.01
    # The controller acts only on what it measures: the sphere lags behind by the hysteresis,
    # but it must have moved in the commanded direction.
    assert df.truth_sphere_angle_rad.iloc[k + 900] > df.truth_sphere_angle_rad.iloc[k - 1]


@pytest.mark.slow
def test_cpa_as_built_reproduces_the_report_failure():
    rig = SimRig(load_rig_params("as-built"), seed=1)
    df = drive_plan(rig, make_plan("cpa"))
    # Zero commanded from 2 s on, after the ratio came down from +1 (initialisation).
    assert df.ratio_desired[(df.t_s >= 0.5) & (df.t_s < 1.5)].max() > 0.9
    storage = (df.t_s >= 6.0) & (df.t_s < 10.0)
    assert np.all(df.ratio_desired[storage] == 0.0)
    # The measured ratio (encoder velocity estimates, eq. 5.2) is 0.2–0.4 (report: 0.3).
    measured = df.ratio_measured[storage]
    assert 0.2 <= measured.mean() <= 0.4
    assert measured.min() > 0.15
    # Load moves while the flywheel is spun up (fig. 5.7): from the encoder, not the truth.
    spec = rig.encoders["load"]
    load_rad = counts_to_angle_rad(df.load_counts.to_numpy(), spec.counts_per_rev, spec.counter_bits)
    assert load_rad[int(np.argmax(df.t_s >= 9.9))] - load_rad[int(np.argmax(df.t_s >= 4.0))] > 10.0
    # The drill had the flywheel at 350 rpm when it was removed.
    assert _at(df, 9.99).flywheel_velocity_est_rad_per_s == pytest.approx(CPA_SPEED_RAD_PER_S, rel=0.02)
    # ... and it drains within 1–2 s of the drill's removal (report: ≈1.5 s).
    after = df[df.t_s >= 10.0]
    stopped = after.t_s[after.truth_flywheel_velocity_rad_per_s < 0.05 * CPA_SPEED_RAD_PER_S]
    assert not stopped.empty
    assert 1.0 <= stopped.iloc[0] - 10.0 <= 2.0
    # The same figures from the log alone (what a real rig records), by summarize_cpa.
    summary = summarize_cpa(df)
    assert 0.2 <= summary.zero_ratio_measured_ratio <= 0.4
    assert summary.storage_load_travel_rad > 10.0
    assert 1.0 <= summary.drain_time_s <= 2.0
    assert summary.motion_duration_s < 2.0  # the motion fails at once


@pytest.mark.slow
def test_cpa_as_simulated_motion_lasts_and_tracks():
    # as-simulated is the report's simulation model (§4.7): no backlash, rolling friction only in
    # the reconfiguration, so the commanded ratio is the ratio.
    rig = SimRig(load_rig_params("as-simulated"), seed=1)
    df = drive_plan(rig, make_plan("cpa"))
    # Zero ratio really is zero here: the load stands still during the storage phase.
    storage = (df.t_s >= 5.0) & (df.t_s < 10.0)
    assert np.abs(df.truth_load_velocity_rad_per_s[storage]).max() < 0.2
    motion = (df.t_s >= 10.0) & (df.t_s < 30.0)
    error_rad = (df.load_angle_ref_rad - df.truth_load_angle_rad)[motion]
    # Tracking for ≥ 20 s: error below 1.5 % of the 4 rad stroke throughout (measured 0.038 rad;
    # the report's ≈0.3 mrad was with an ideal ratio actuator; the load encoder's resolution
    # alone is 3.1 mrad here).
    assert np.abs(error_rad).max() < 0.06
    # The load did move: it covered the strokes of the profile (each 4 rad, 3 s period).
    travelled = np.abs(np.diff(df.truth_load_angle_rad[motion].to_numpy())).sum()
    assert travelled > 0.8 * 4.0 * (20.0 / 3.0)
    # The flywheel still has energy at 30 s.
    assert _at(df, 30.0).truth_flywheel_velocity_rad_per_s > 10.0
    summary = summarize_cpa(df)
    assert abs(summary.zero_ratio_measured_ratio) < 0.05
    assert summary.motion_duration_s >= 20.0  # report §4.7: ≈25 s (measured here: 25.6 s)
