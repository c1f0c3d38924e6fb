"""Drive train of the simulator: energy, the rigid limit (eq. 4.1), report §3.2 criteria, friction sets."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dhcvt.acquisition.rig import RigCommand
from dhcvt.acquisition.rig_params import FrictionParams, load_rig_params
from dhcvt.acquisition.sim import SimRig
from dhcvt.acquisition.sim.testing import run_motor_angle_profile

W350 = 350 * math.pi / 30  # report §3.3.2: 350 rpm


def lossless(name: str = "as-built"):
    p = load_rig_params(name)
    return dataclasses.replace(p, input_friction=FrictionParams(), output_friction=FrictionParams())


def trapezoid(n: int, levels_rad: list[float], ramp: int, hold: int) -> np.ndarray:
    """Motor angle profile through ``levels_rad``: ramps of ``ramp`` samples, holds of ``hold``."""
    out = [np.zeros(hold)]
    last = 0.0
    for lv in levels_rad:
        out.append(np.linspace(last, lv, ramp))
        out.append(np.full(hold, lv))
        last = lv
    x = np.concatenate(out)
    return np.concatenate([x, np.full(max(0, n - x.size), last)])[:n]


@pytest.fixture(scope="module")
def varying_ratio_run():
    """20 s of the lossless drive train at 350 rpm while the motor moves the ratio 0 → ≈+1 → 0 → ≈−1 → 0."""
    p = lossless()
    rig = SimRig(p, encoder_noise=False, initial_flywheel_velocity_rad_per_s=W350)
    phi_hi = float(p.ratio_map.sphere_angle_rad(1.5))
    phi_lo = float(p.ratio_map.sphere_angle_rad(-1.5))
    m_hi = float(p.motor_to_sphere.motor_angle_rad(phi_hi))
    m_lo = float(p.motor_to_sphere.motor_angle_rad(phi_lo))
    cmd = trapezoid(20000, [m_hi, 0.0, m_lo, 0.0], ramp=3000, hold=1500)
    keys = ("ratio", "flywheel_velocity_rad_per_s", "load_velocity_rad_per_s",
            "fixed_hemisphere_velocity_rad_per_s", "kinetic_energy_J", "spring_energy_J",
            "dissipated_energy_J", "drive_work_J")
    log = run_motor_angle_profile(rig, cmd, truth_keys=keys)
    return p, rig, log


def test_energy_ledger_lossless_varying_ratio(varying_ratio_run):
    """Kinetic + spring energy + damper dissipation is conserved to round-off (midpoint rule)."""
    p, rig, log = varying_ratio_run
    r = log["ratio"]
    assert r.max() > 0.8 and r.min() < -0.8  # the ratio really varied (the hysteresis eats ≈0.5)
    E = log["kinetic_energy_J"] + log["spring_energy_J"] + log["dissipated_energy_J"] - log["drive_work_J"]
    drift = np.max(np.abs(E - E[0])) / E[0]
    assert drift < 1e-6
    assert abs(rig.energy_balance_J()) / E[0] < 1e-6
    # the dampers did dissipate something, so the ledger is not trivially the kinetic energy
    assert log["dissipated_energy_J"][-1] > 0


def test_rigid_limit_eq_4_1(varying_ratio_run):
    """Rigid reduced model (eq. 4.1): ω_f²·(I_f + (J_h + I_l)·r²) is invariant; ω_f follows it."""
    p, rig, log = varying_ratio_run
    dt = p.drive_train
    J_out = dt.fixed_hemisphere_inertia_kg_m2 + dt.load_inertia_kg_m2
    r, wf = log["ratio"], log["flywheel_velocity_rad_per_s"]
    wf_rigid = W350 * np.sqrt(dt.flywheel_inertia_kg_m2 / (dt.flywheel_inertia_kg_m2 + J_out * r**2))
    assert np.max(np.abs(wf - wf_rigid)) / W350 < 1e-4
    # the flywheel does give energy away at |r| = 1 (the check above is not vacuous)
    assert wf.min() < 0.99 * W350
    # and the load runs at r·ω_f (the transformer relation) up to the spring deflection
    assert np.max(np.abs(log["load_velocity_rad_per_s"] - r * wf)) < 1e-3 * W350


def test_eq_4_1_load_acceleration(varying_ratio_run):
    """φ̈_l = (I_f/I_l)(ṙ/r³)φ̇_l / (1 + I_f/(I_l r²)) (eq. 4.1) with I_l → J_h + I_l, where |r| > 0.3."""
    p, rig, log = varying_ratio_run
    dt = p.drive_train
    J_out = dt.fixed_hemisphere_inertia_kg_m2 + dt.load_inertia_kg_m2
    If = dt.flywheel_inertia_kg_m2
    h = p.control_period_s
    r, wl = log["ratio"], log["load_velocity_rad_per_s"]
    rdot = np.gradient(r, h)
    acc = np.gradient(wl, h)
    mask = (np.abs(r) > 0.3) & (np.abs(rdot) > 0.1)
    assert mask.sum() > 1000
    r, rdot, wl, acc = r[mask], rdot[mask], wl[mask], acc[mask]
    pred = (If / J_out) * (rdot / r**3) * wl / (1 + If / (J_out * r**2))
    err = np.abs(acc - pred)
    assert np.median(err) < 0.02 * np.median(np.abs(pred))


def test_report_3_2_verification_criteria(varying_ratio_run):
    """Report §3.2: (1, 2) ratio up accelerates the load, ratio down decelerates it; (3) r = 0
    keeps the load still; (4) energy moves between flywheel and load when r ≠ 0."""
    p, rig, log = varying_ratio_run
    r, wl, wf = log["ratio"], log["load_velocity_rad_per_s"], log["flywheel_velocity_rad_per_s"]
    rdot = np.gradient(r, 0.001)
    dwl = np.gradient(wl, 0.001)
    up = rdot > 0.05
    down = rdot < -0.05
    assert up.sum() > 1000 and down.sum() > 1000
    assert np.all(dwl[up] > 0)  # criteria 1 and 2
    assert np.all(dwl[down] < 0)
    # criterion 3: during the first hold the ratio is zero and so is the load velocity
    hold = slice(0, 1400)
    assert np.max(np.abs(r[hold])) < 1e-4
    assert np.max(np.abs(wl[hold])) < 1e-4 * W350
    # criterion 4: the flywheel's loss is the output side's gain (kinetic, up to spring + damper terms)
    Ef = 0.5 * p.drive_train.flywheel_inertia_kg_m2 * wf**2
    E_out = log["kinetic_energy_J"] - Ef
    k = int(np.argmax(np.abs(r)))
    assert E_out[k] > 1e-3  # energy did move
    assert (Ef[0] - Ef[k]) == pytest.approx(E_out[k] - E_out[0], rel=1e-3)
    # and it goes back to the flywheel as |r| falls again (the hysteresis leaves r ≠ 0 at the end)
    k2 = k + int(np.argmin(np.abs(r[k:k + 4000])))
    assert abs(r[k2]) < 0.5 * abs(r[k])
    assert Ef[k2] > Ef[k]


def spin_down(name: str, seconds: float, ratio: float = 0.0) -> np.ndarray:
    rig = SimRig(load_rig_params(name), encoder_noise=False, initial_ratio=ratio,
                 initial_flywheel_velocity_rad_per_s=W350)
    n = int(round(seconds / rig.control_period_s))
    w = np.empty(n)
    for k in range(n):
        w[k] = rig.read().truth["flywheel_velocity_rad_per_s"]
        rig.advance()
    return w


def test_as_built_drains_350_rpm_in_1_to_2_s():
    """Report §5.3, fig. 5.5: the flywheel's energy at 350 rpm lasted ≈1.5 s."""
    w = spin_down("as-built", 3.0)
    stopped = np.flatnonzero(w < 0.01 * W350)
    assert stopped.size > 0
    t_stop = stopped[0] * 0.001
    assert 1.0 <= t_stop <= 2.0
    assert w.min() > -1e-9 * W350  # friction stops it, it does not reverse it


def test_as_simulated_keeps_its_energy_at_ratio_zero():
    """Report §4.7.3: friction only after the transmission, none at r = 0 (≈25 s of motion)."""
    w = spin_down("as-simulated", 5.0)
    assert w[-1] > 0.98 * W350


def test_hand_drill_spins_up_the_flywheel():
    p = load_rig_params("as-built")
    rig = SimRig(p, encoder_noise=False)
    for _ in range(6000):  # 6 s at full drill torque (report table 5.1: 4 to 10 s)
        rig.write(RigCommand(drive_torque_Nm=1.0))
        rig.advance()
    w = rig.read().truth["flywheel_velocity_rad_per_s"]
    assert w > W350
    assert w < p.drive_no_load_speed_rad_per_s
    # a command above the limit is clipped
    rig.write(RigCommand(drive_torque_Nm=100.0))
    rig.advance()
    assert rig.read().truth["drive_torque_applied_Nm"] <= p.drive_torque_limit_Nm


def test_drive_torque_inside_the_envelope_arrives_as_commanded():
    # Rig protocol: drive_torque_Nm is the torque at the flywheel shaft. A friction feed-forward
    # (report §6.2 rec. 3) of 0.45 N·m at 350 rpm is well inside the source's envelope
    # (limit·(1 − ω/ω_nl) ≈ 2.1 N·m there), so it must arrive unchanged; only commands beyond
    # the envelope are cut to it.
    p = load_rig_params("as-built")
    rig = SimRig(p, encoder_noise=False, initial_flywheel_velocity_rad_per_s=W350)
    rig.write(RigCommand(drive_torque_Nm=0.45))
    rig.advance()
    assert rig.read().truth["drive_torque_applied_Nm"] == pytest.approx(0.45, rel=1e-12)
    w = rig.read().truth["flywheel_velocity_rad_per_s"]
    rig.write(RigCommand(drive_torque_Nm=p.drive_torque_limit_Nm))
    rig.advance()
    envelope = p.drive_torque_limit_Nm * (1.0 - w / p.drive_no_load_speed_rad_per_s)
    assert rig.read().truth["drive_torque_applied_Nm"] == pytest.approx(envelope, rel=0.02)
    assert rig.read().truth["drive_torque_applied_Nm"] < p.drive_torque_limit_Nm
