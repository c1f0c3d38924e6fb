"""Rig parameters: shipped sets, round trips, hash, error messages, and the report's numbers."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import pytest

from dhcvt.acquisition.errors import RigParameterError
from dhcvt.acquisition.rig_params import (
    RIGS_DIR,
    FrictionParams,
    RigParams,
    disc_inertia_kg_m2,
    disc_mass_kg,
    disc_thickness_for_inertia_m,
    kinetic_energy_J,
    load_rig_params,
)

RPM = math.pi / 30.0


@pytest.mark.parametrize("name", ["as-built", "as-simulated"])
def test_shipped_sets_load_with_report_values(name):
    p = load_rig_params(name)
    assert p.name == name
    assert p.control_period_s == 0.001
    assert p.physics_steps_per_control >= 10
    assert p.drive_train.flywheel_inertia_kg_m2 == 0.0155  # report §3.3.2
    assert p.drive_train.load_inertia_kg_m2 == 6.3e-4  # report eq. 3.2
    assert (p.ratio_min, p.ratio_max) == (-3.5, 3.5)  # report §3.1.6
    assert p.encoders["load"].counts_per_rev == 2000  # report B.2
    rc = p.reconfiguration
    assert rc.gearbox_ratio == 35.0 and rc.lever_length_m == 0.12 and rc.frame_mass_kg == 4.5  # table A.2
    assert rc.gravity_compensator_stiffness_N_per_m == 1800.0  # table A.2
    assert rc.reduction() == pytest.approx(35 * 28.22 / 4.9)


def test_shipped_sets_differ_only_where_documented():
    """as-simulated is the report's simulation model (§4.7.3, fig. 3.15): no input friction, and a
    reconfiguration mechanism without backlash and with rolling friction only."""
    a, b = load_rig_params("as-built"), load_rig_params("as-simulated")
    assert a.drive_train == b.drive_train and a.output_friction == b.output_friction
    assert a.input_friction.coulomb_torque_Nm > 0.1 > b.input_friction.coulomb_torque_Nm
    ra, rb = a.reconfiguration, b.reconfiguration
    differing = {f.name for f in dataclasses.fields(ra) if getattr(ra, f.name) != getattr(rb, f.name)}
    assert differing == {"gearbox_backlash_rad", "lugre_coulomb_torque_Nm", "lugre_static_torque_Nm"}
    assert rb.gearbox_backlash_rad == 0.0 and rb.lugre_coulomb_torque_Nm < 0.1 * ra.lugre_coulomb_torque_Nm


def test_round_trip_and_hash(tmp_path):
    p = load_rig_params("as-built")
    d = p.to_dict()
    json.dumps(d, allow_nan=False)  # JSON-serialisable for the dataset metadata
    q = RigParams.from_dict(json.loads(json.dumps(d)))
    assert q == p
    assert q.parameter_hash() == p.parameter_hash()
    assert re.fullmatch(r"[0-9a-f]{16}", p.parameter_hash())
    changed = dataclasses.replace(
        p, drive_train=dataclasses.replace(p.drive_train, flywheel_inertia_kg_m2=0.0156)
    )
    assert changed.parameter_hash() != p.parameter_hash()
    # a copied file loads to the same parameters (the user's starting point)
    path = tmp_path / "copy.toml"
    path.write_text((RIGS_DIR / "as-built.toml").read_text())
    assert load_rig_params(path) == p
    assert load_rig_params(str(path)).parameter_hash() == p.parameter_hash()


def _edited(tmp_path, old: str, new: str):
    text = (RIGS_DIR / "as-built.toml").read_text()
    assert old in text
    path = tmp_path / "edited.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("flywheel_inertia_kg_m2 = 0.0155", "flywheel_inertia_kg_m2 = -1.0", "drive_train.flywheel_inertia_kg_m2"),
        ("flywheel_inertia_kg_m2 = 0.0155", "", "drive_train.flywheel_inertia_kg_m2"),
        ("flywheel_inertia_kg_m2 = 0.0155", 'flywheel_inertia_kg_m2 = "heavy"', "drive_train.flywheel_inertia_kg_m2"),
        ("flywheel_inertia_kg_m2 = 0.0155", "flywheel_inertia_kg = 0.0155", "drive_train.flywheel_inertia_kg"),
        ("lugre_coulomb_torque_Nm = 32.0", "lugre_coulomb_torque_Nm = 40.0", "lugre_static_torque_Nm"),
        ("physics_steps_per_control = 10", "physics_steps_per_control = 5", "physics_steps_per_control"),
        ("belt_rigid = false", "belt_rigid = 0", "reconfiguration.belt_rigid"),
        ("counts_per_rev = 2000", "counts_per_rev = 0", "encoders.flywheel"),
        ("planetary_constant = 3.55205047318612", "planetary_constant = -3.5", "ratio_map"),
        ("ratio_max = 3.5", "ratio_max = 3.9", "ratio_max"),
    ],
)
def test_bad_or_missing_key_names_file_and_key(tmp_path, old, new, key):
    path = _edited(tmp_path, old, new)
    with pytest.raises(RigParameterError) as err:
        load_rig_params(path)
    msg = str(err.value)
    assert str(path) in msg
    assert key in msg


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(RigParameterError, match="nope.toml"):
        load_rig_params(tmp_path / "nope.toml")
    with pytest.raises(RigParameterError, match="not a shipped rig"):
        load_rig_params("as-bulit")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(RigParameterError, match="bad.toml: not valid TOML"):
        load_rig_params(bad)


def test_from_dict_errors_name_the_key():
    d = load_rig_params("as-built").to_dict()
    del d["reconfiguration"]["frame_mass_kg"]
    with pytest.raises(RigParameterError, match=r"<dict>: missing key 'reconfiguration.frame_mass_kg'"):
        RigParams.from_dict(d)


def test_friction_is_odd_and_has_stribeck_peak():
    f = FrictionParams(0.3, 0.004, 0.05, 0.5, 0.01)
    for v in (0.001, 0.05, 1.0, 30.0):
        assert f.torque_Nm(-v) == -f.torque_Nm(v)
    assert f.torque_Nm(0.05) > f.torque_Nm(2.0) - 0.004 * 2.0  # static level above Coulomb
    assert f.torque_Nm(30.0) == pytest.approx(0.3 + 0.004 * 30.0, rel=1e-9)


def test_reflected_inertia_and_gravity_residual():
    rc = load_rig_params("as-built").reconfiguration
    N = 35 * 28.22 / 4.9
    # table A.2: motor + gearbox + (frame as a point mass on the 0.12 m lever + pulley) / N²
    expected = 2.12e-6 + 1.7692e-7 + (4.5 * 0.12**2 + 3.45035e-6) / N**2
    assert rc.reflected_inertia_at_motor_kg_m2() == pytest.approx(expected, rel=1e-12)
    phi_bal = rc.gravity_balance_sphere_angle_rad
    assert abs(rc.gravity_residual_torque_at_motor_Nm(phi_bal)) < 1e-12
    # below the balance point the compensator spring over-lifts: the motor must pull down
    lo, hi = rc.gravity_residual_torque_at_motor_Nm(phi_bal - 0.3), rc.gravity_residual_torque_at_motor_Nm(phi_bal + 0.2)
    assert lo < 0 < hi
    # static holding torque: motor torque·N balances gravity + spring on the lever
    phi = 0.5
    tau_lever = -4.5 * rc.gravity_m_per_s2 * 0.12 * math.cos(phi) + 1800 * 0.12**2 * (
        rc.compensator_neutral_sphere_angle_rad() - phi
    )
    assert rc.gravity_residual_torque_at_motor_Nm(phi) * N == pytest.approx(-tau_lever, rel=1e-12)
    # the motor can hold the worst residual over the stroke plus the contact friction, with margin
    p = load_rig_params("as-built")
    worst = max(abs(rc.gravity_residual_torque_at_motor_Nm(x)) for x in (p.sphere_angle_min_rad, p.sphere_angle_max_rad))
    friction = rc.lugre_static_torque_Nm * rc.contact_force_scale(p.sphere_angle_max_rad, 60.0) / N
    assert worst + friction < 0.8 * rc.motor_torque_limit_Nm
    # the frame mode sits above the ratio loop's ≈100 rad/s bandwidth (DESIGN §3)
    assert rc.frame_mode_rad_per_s() > 150.0


def test_flywheel_energy_eq_3_4():
    # report eq. 3.4: ½·0.0155·(350·π/30)² = 10.42 J
    p = load_rig_params("as-built")
    assert kinetic_energy_J(p.drive_train.flywheel_inertia_kg_m2, 350 * RPM) == pytest.approx(10.42, rel=2e-3)
    # and eq. 3.1 (the initial, unrealistic choice): ½·0.25·(6000·π/30)² = 49348 J
    assert kinetic_energy_J(0.25, 6000 * RPM) == pytest.approx(49348, rel=1e-4)


def test_flywheel_geometry_eq_3_6():
    # report §3.3.2: brass 8500 kg/m³, h = 3 mm, r_o = 140 mm, r_i = 17 mm → I_f = 0.0155, m = 1.55 kg
    rho, h, ro, ri = 8500.0, 0.003, 0.14, 0.017
    assert disc_inertia_kg_m2(rho, h, ro, ri) == pytest.approx(0.0155, rel=1e-2)
    assert disc_mass_kg(rho, h, ro, ri) == pytest.approx(1.55, rel=1e-2)
    # eq. 3.6 solved for h gives the 3 mm back from the design inertia
    assert disc_thickness_for_inertia_m(0.0155, rho, ro, ri) == pytest.approx(0.003, rel=1e-2)


def test_load_disc_eq_3_2():
    # report §3.1.3: aluminium load disc of ≈0.5 kg with I_l = ½πρh(r_o⁴ − r_i⁴) = 6.3e-4 kg·m².
    # The report prints no dimensions; eq. 3.2 with m = πρh(r_o² − r_i²) means
    # I = ½·m·(r_o² + r_i²), so a solid 0.5 kg disc needs r_o = sqrt(2·6.3e-4/0.5) = 50.2 mm.
    rho, m, I_l = 2700.0, 0.5, 6.3e-4
    ro = math.sqrt(2 * I_l / m)
    h = m / (math.pi * rho * ro**2)
    assert disc_mass_kg(rho, h, ro, 0.0) == pytest.approx(0.5, rel=1e-12)
    assert disc_inertia_kg_m2(rho, h, ro, 0.0) == pytest.approx(I_l, rel=1e-12)
    assert 1000 * ro == pytest.approx(50.2, abs=0.05)
    # the identity I = ½·m·(r_o² + r_i²) for an annulus, checked independently of the helpers
    rho, h, ro, ri = 2700.0, 0.02, 0.05, 0.01
    assert disc_inertia_kg_m2(rho, h, ro, ri) == pytest.approx(0.5 * disc_mass_kg(rho, h, ro, ri) * (ro**2 + ri**2))
    assert load_rig_params("as-built").drive_train.load_inertia_kg_m2 == I_l


def test_transmission_stiffness_belt_and_flex_arm_in_series():
    rc = load_rig_params("as-built").reconfiguration
    kb = 7.5e6 * 0.02822**2  # table A.2 belt stiffness at the 28.22 mm pulley, N·m/rad
    kf = rc.flex_arm_stiffness_Nm_per_rad
    assert rc.transmission_stiffness_Nm_per_rad() == pytest.approx(kb * kf / (kb + kf), rel=1e-12)
    rigid = dataclasses.replace(rc, belt_rigid=True)
    assert rigid.transmission_stiffness_Nm_per_rad() == kf
    assert rigid.frame_mode_rad_per_s() > rc.frame_mode_rad_per_s()
    # gearbox backlash at the gearbox output, seen at the lever through the belt (÷ 28.22/4.9)
    assert rc.backlash_at_lever_rad() == pytest.approx(rc.gearbox_backlash_rad * 4.9 / 28.22)
