"""What each plan does on the simulator: schedules, state machines, plug-ins."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dhcvt.acquisition.control import CoulombViscousFeedForward
from dhcvt.acquisition.plans import drive_plan, make_plan
from dhcvt.acquisition.plans.cpa import load_input_friction
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import SimRig
from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.ident.encoder import counts_to_angle_rad

CPA_SPEED_RAD_PER_S = 350 * 2 * np.pi / 60  # report §5.3


def _rig(name="as-built", seed=7):
    return SimRig(load_rig_params(name), seed=seed)


# --- schedules (no rig) ----------------------------------------------------------------------


def _extrema(schedule):
    v = np.array(schedule.values)
    keep = [0] + [i for i in range(1, len(v) - 1) if (v[i] - v[i - 1]) * (v[i + 1] - v[i]) < 0] + [len(v) - 1]
    return [round(float(v[i]), 9) for i in keep]


def test_minor_loops_schedule_nested_triangles_and_forcs():
    plan = make_plan("minor-loops", centres=(0.5,), amplitudes=(1.0, 0.5), forc_count=2, rate_per_s=0.5)
    # 0 → c, triangles c±1 then c±0.5, FORCs from the top c+1 down to c and c−1, back to 0.
    assert _extrema(plan.schedule) == [0.0, 1.5, -0.5, 1.0, 0.0, 1.5, 0.5, 1.5, -0.5, 1.5, 0.0]
    slopes = np.abs(np.diff(plan.schedule.values) / np.diff(plan.schedule.t_s))
    assert np.allclose(slopes[np.isfinite(slopes) & (slopes > 0)], 0.5)


def test_ratio_test_schedule_steps_and_ramp_rates():
    plan = make_plan("ratio-test", step_ratios=(1.0, -1.0), ramp_rates_per_s=(0.5, 2.0), hold_s=1.0)
    s = plan.schedule
    t = np.array(s.t_s)
    v = np.array(s.values)
    steps = v[1:][np.diff(t) == 0]
    assert list(steps[:2]) == [1.0, -1.0]
    rates = {round(abs(float(dv / dt)), 9) for dv, dt in zip(np.diff(v), np.diff(t), strict=True) if dt > 0 and dv != 0}
    assert rates == {0.5, 2.0}
    assert v.max() == 3.5 and v.min() == -3.5


def test_sweep_schedule_covers_range_and_back():
    plan = make_plan("sweep", ratio_min=-3.0, ratio_max=2.0, rate_per_s=0.5, n_cycles=2)
    assert _extrema(plan.schedule) == [0.0, 2.0, -3.0, 2.0, -3.0, 0.0]
    assert plan.duration_s() == pytest.approx(5.0 + 2 * 10.0 / 0.5 + 11.0)


def test_staircase_levels_up_and_down():
    plan = make_plan("staircase")
    lv = np.array(plan.levels)
    assert lv[0] == -3.5 and lv.max() == 3.5 and lv[-1] == -3.5
    assert np.allclose(np.abs(np.diff(lv)), 0.5)  # report exp. 3: steps of 0.5


# --- on the simulator ------------------------------------------------------------------------


@pytest.mark.slow
def test_staircase_holds_until_settled_and_shows_hysteresis():
    plan = make_plan(
        "staircase", ratio_min=-1.0, ratio_max=1.0, init_time_s=3.0, transition_rate_per_s=1.0,
        min_hold_s=1.0, max_hold_s=3.0, settle_window_s=0.3, settle_tolerance=0.02,
    )
    df = drive_plan(_rig(), plan)
    assert df.level_index.iloc[-1] == len(plan.levels) - 1  # every level visited
    settled = df[df.level_settled_flag == 1.0]
    assert set(settled.level_index.astype(int)) == set(range(len(plan.levels)))
    # Static points: at desired 0 the ratio measured on the way down exceeds the way up (the
    # report's loop around r = 0, figs. 5.9 and 5.12).
    up = settled[(settled.level_index == plan.levels.index(0.0))].ratio_measured.mean()
    down_index = len(plan.levels) - 1 - plan.levels.index(0.0)
    down = settled[(settled.level_index == down_index)].ratio_measured.mean()
    assert down - up > 0.2
    # Settled holds are shorter than the maximum: the plan ended before its upper bound.
    assert df.t_s.iloc[-1] < plan.duration_s() - 1.0


@pytest.mark.slow
def test_spin_down_as_built_drains_like_the_report():
    plan = make_plan("spin-down", speeds_rad_per_s=(CPA_SPEED_RAD_PER_S,), ratios=(0.0, 1.0), coast_timeout_s=10.0)
    df = drive_plan(_rig(), plan)
    assert sorted(set(df.run_index.astype(int))) == [0, 1]
    for run in (0, 1):
        coast = df[(df.run_index == run) & (df.phase_index == 3)]
        assert (coast.drive_torque_Nm == 0.0).all()
        w0 = coast.truth_flywheel_velocity_rad_per_s.iloc[0]
        assert w0 >= 0.97 * CPA_SPEED_RAD_PER_S
        duration = coast.t_s.iloc[-1] - coast.t_s.iloc[0]
        if run == 0:
            assert 1.0 <= duration <= 2.0  # report §5.3: ≈1.5 s at zero ratio
        else:
            assert duration < 10.0  # ended by the stop speed, not the timeout
    # The second block ran at the commanded fixed ratio.
    block = df[(df.run_index == 1) & (df.phase_index == 3)]
    assert np.allclose(block.ratio_desired, 1.0)


def test_friction_sweep_constant_velocities_both_directions():
    plan = make_plan("friction-sweep", velocities_rad_per_s=(20.0,), ratio_low=-0.5, ratio_high=0.5, init_time_s=1.0, dwell_s=0.5)
    df = drive_plan(_rig(), plan)
    v_cmd = df.motor_velocity_cmd_rad_per_s
    assert set(np.round(np.unique(v_cmd[df.phase_index == 1]), 6)) == {-20.0, 0.0, 20.0}
    for sign in (1.0, -1.0):
        ramp = df[np.isclose(v_cmd, sign * 20.0)]
        middle = ramp.iloc[len(ramp) // 4 : 3 * len(ramp) // 4]
        assert middle.truth_motor_velocity_rad_per_s.mean() == pytest.approx(sign * 20.0, rel=0.05)
        mean_torque = middle.motor_torque_Nm.mean()
        assert np.sign(mean_torque) == sign  # friction opposes the motion


@pytest.mark.slow
def test_cpa_compensator_hook_and_input_friction_feedforward():
    class Nominal:
        """A stand-in compensator: the nominal map, counting its calls."""

        def __init__(self, motor_to_sphere):
            self.m2s = motor_to_sphere
            self.calls = 0
            self.resets = 0

        def step(self, desired_sphere_angle_rad):
            self.calls += 1
            return float(self.m2s.motor_angle_rad(desired_sphere_angle_rad)) + 1.0

        def reset(self):
            self.resets += 1

    params = load_rig_params("as-built")
    comp = Nominal(params.motor_to_sphere)
    short = dict(motion_time_s=3.0)
    plan = make_plan("cpa", compensator=comp, **short)
    df = drive_plan(SimRig(params, seed=1), plan)
    assert comp.calls == len(df) and comp.resets >= 1
    assert (df.compensator_enabled_flag == 1.0).all()
    phi = params.ratio_map.sphere_angle_rad(df.ratio_desired.to_numpy())
    np.testing.assert_allclose(df.motor_angle_cmd_rad, params.motor_to_sphere.motor_angle_rad(phi) + 1.0, atol=1e-9)
    assert "Nominal" in plan.parameters()["compensator"]

    # Input friction feed-forward (report §6.2 rec. 3): offsetting 90 % of the input friction
    # keeps the flywheel turning over twice as long as on the bare as-built rig (measured: 2.9 s
    # vs 1.2 s to 5 % speed; the rest drains through the load side while the uncompensated
    # hysteresis makes the servo swing the ratio).
    fr = params.input_friction
    ff = CoulombViscousFeedForward(fr.coulomb_torque_Nm, fr.viscous_Nm_s_per_rad, fraction=0.9)
    with_ff = drive_plan(SimRig(params, seed=1), make_plan("cpa", input_friction=ff, **short))
    without = drive_plan(SimRig(params, seed=1), make_plan("cpa", **short))
    motion = with_ff.t_s >= 10.0
    np.testing.assert_allclose(
        with_ff.drive_torque_Nm[motion],
        [ff.torque_Nm(w) for w in with_ff.flywheel_velocity_est_rad_per_s[motion]],
        atol=1e-12,
    )
    def time_to_5_percent(df):
        after = df[df.t_s >= 10.0]
        slow = after.t_s[after.truth_flywheel_velocity_rad_per_s < 0.05 * CPA_SPEED_RAD_PER_S]
        return (slow.iloc[0] if len(slow) else after.t_s.iloc[-1]) - 10.0

    assert time_to_5_percent(with_ff) > 2.0 * time_to_5_percent(without)


def test_input_friction_from_json(tmp_path):
    path = tmp_path / "friction.json"
    path.write_text(json.dumps({"input": {"coulomb_torque_Nm": 0.3, "viscous_Nm_s_per_rad": 0.004}}))
    ff = load_input_friction(str(path), fraction=0.5)
    assert ff.torque_Nm(10.0) == pytest.approx(0.5 * (0.3 * np.tanh(20.0) + 0.04))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"input": {"coulomb_torque_Nm": 0.3}}))
    with pytest.raises(InvalidParameterError, match="viscous_Nm_s_per_rad"):
        load_input_friction(str(bad))
    with pytest.raises(InvalidParameterError, match="input_friction"):
        make_plan("cpa", input_friction=object())
    null = tmp_path / "null.json"
    null.write_text(json.dumps({"input": None, "reconfiguration": {"coulomb_torque_Nm": 0.05, "viscous_Nm_s_per_rad": 1e-4}}))
    with pytest.raises(InvalidParameterError, match="'input' missing or null"):
        load_input_friction(str(null))
    # The reconfiguration section feeds the ratio controller's friction feed-forward.
    plan = make_plan("cpa", reconfiguration_friction=str(null))
    plan.dt_s = 0.001
    controller = plan.make_ratio_controller(load_rig_params("as-built"))
    assert controller.params.coulomb_torque_Nm == 0.05 and controller.params.viscous_Nm_s_per_rad == 1e-4
    assert make_plan("cpa", reconfiguration_friction="0.1,0.001").reconfiguration_friction == (0.1, 0.001)


def test_cpa_loads_a_hysteresis_compensator_json(tmp_path):
    # The hook with the hysteresis package's own document and streaming compensator: a small
    # classical PI from motor angle (rad) to sphere angle (rad) around the nominal reduction.
    from dhcvt import hysteresis
    params = load_rig_params("as-built")
    red = params.motor_to_sphere.reduction
    phi0 = params.motor_to_sphere.sphere_angle_at_motor_zero_rad
    forward = hysteresis.PIParameters(thresholds=(0.0, 2.0, 6.0), weights=(0.6 / red, 0.25 / red, 0.15 / red), offset=phi0)
    path = tmp_path / "comp.json"
    hysteresis.save_compensator(
        path, forward, input_name="motor_angle", input_unit="rad", output_name="sphere_angle",
        output_unit="rad", valid_input_range=(-130.0, 60.0),
    )
    plan = make_plan("cpa", compensator=str(path), motion_time_s=1.0)
    assert plan.parameters()["compensator"] == str(path)
    df = drive_plan(SimRig(params, seed=1), plan)
    assert (df.compensator_enabled_flag == 1.0).all()
    # Same commands as the document's compensator run offline from a virgin state at the
    # first measured motor angle.
    spec = params.encoders["motor"]
    m0 = float(counts_to_angle_rad(df.motor_counts.to_numpy()[:1], spec.counts_per_rev, spec.counter_bits)[0])
    offline = hysteresis.load_compensator(path).compensator(initial_input=m0)
    phi = params.ratio_map.sphere_angle_rad(df.ratio_desired.to_numpy())
    np.testing.assert_allclose(df.motor_angle_cmd_rad, offline.apply(phi), rtol=0, atol=1e-9)
    # and not simply the nominal map.
    assert np.abs(df.motor_angle_cmd_rad - params.motor_to_sphere.motor_angle_rad(phi)).max() > 0.5


def test_run_cpa_writes_dataset_and_summary_matches_in_memory(tmp_path):
    from dhcvt.acquisition.plans import run_cpa

    short = dict(motion_time_s=2.0)
    result, summary = run_cpa(SimRig(load_rig_params("as-built"), seed=4), tmp_path / "cpa", **short)
    assert result.status == "complete"
    frame, summary_mem = run_cpa(SimRig(load_rig_params("as-built"), seed=4), **short)
    # The dataset round trip (CSV text) keeps the figures to the written precision.
    for key, value in summary_mem.to_dict().items():
        assert getattr(summary, key) == pytest.approx(value, rel=1e-6, abs=1e-9), key
    assert summary.flywheel_speed_at_motion_start_rad_per_s == pytest.approx(CPA_SPEED_RAD_PER_S, rel=0.02)
