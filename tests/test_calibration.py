"""A rig calibrated from data (report §6.2 rec. 4): friction and inertias from the fits, the
hysteresis mechanism fitted so that the simulated loops match the measured ones.

The datasets come from the as-built simulator through its encoders; the calibration reads no
truth column, and the as-built parameters are compared against only here.
"""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.cli import main
from dhcvt.validation.calibration import (
    calibrate_rig,
    loop_residuals_rad,
    rig_from_fits,
    write_calibration,
)
from dhcvt.validation.rig_file import replace_rig_values, rig_value, write_rig_toml

SWEEP_SHORT = {"ratio_min": -2.0, "ratio_max": 2.0, "rate_per_s": 0.7, "settle_s": 1.0}
SPIN_DOWN_SHORT = {"ratios": (0.0, 1.5, -1.5), "speeds_rad_per_s": (36.651914291880914, 20.0)}
BACKLASH = "reconfiguration.gearbox_backlash_rad"
LUGRE = "reconfiguration.lugre_coulomb_torque_Nm"

#: The acceptance's starting point: friction and backlash all 40 % off (some up, some down).
OFF = {
    "input_friction.coulomb_torque_Nm": 1.4, "input_friction.viscous_Nm_s_per_rad": 1.4,
    "input_friction.stribeck_torque_Nm": 1.4, "output_friction.coulomb_torque_Nm": 0.6,
    "output_friction.viscous_Nm_s_per_rad": 1.4, BACKLASH: 1.4, LUGRE: 0.6,
    "reconfiguration.lugre_static_torque_Nm": 0.6,
}


def _off_base(tmp_path):
    p = load_rig_params("as-built")
    q = replace_rig_values(p, {k: rig_value(p, k) * f for k, f in OFF.items()}, name="off")
    return write_rig_toml(tmp_path / "base-off.toml", q)


@pytest.fixture(scope="module")
def identified(sim_dataset, tmp_path_factory):
    """Short identification on the as-built simulator: friction fit and a short sweep."""
    from dhcvt.ident.friction import fit_friction_datasets

    spin = sim_dataset("spin-down", seed=4, truth=(), **SPIN_DOWN_SHORT)
    sweep = sim_dataset("sweep", seed=4, truth=("sphere_angle_rad",), **SWEEP_SHORT)
    out = tmp_path_factory.mktemp("fit") / "friction.json"
    fit_friction_datasets([spin], out, figures=False)
    return SimpleNamespace(friction=out, sweep=sweep)


def test_loop_residuals_of_an_independent_record_pair():
    # two records of the same schedule: the simulated one lags by 0.01 rad and is sampled on
    # another grid; block means of 0.5 s keep the offset and drop an alternating jitter
    t = np.arange(0.0, 10.0, 0.01)
    phi = 0.8 + 0.2 * np.sin(t)
    jitter = 0.003 * (-1.0) ** np.arange(t.size)
    meas = SimpleNamespace(t_s=t, sphere_angle_rad=phi + jitter, n_pairs=t.size)
    t2 = np.arange(0.0, 10.0, 0.013)
    sim = SimpleNamespace(t_s=t2, sphere_angle_rad=0.8 + 0.2 * np.sin(t2) + 0.01)
    r = loop_residuals_rad(meas, sim, block_s=0.5)
    assert r.shape == (20,)
    assert np.allclose(r, 0.01, atol=2e-4)
    empty = loop_residuals_rad(meas, SimpleNamespace(t_s=np.zeros(0), sphere_angle_rad=np.zeros(0)))
    assert np.all(empty == math.pi / 2)


def test_values_from_a_hand_written_friction_document():
    base = load_rig_params("as-built")
    m = base.reconfiguration
    N = m.reduction()
    doc = {
        "format": "dhcvt-friction",
        "input": {"coulomb_torque_Nm": 0.41, "viscous_Nm_s_per_rad": 0.005},
        "output": {"coulomb_torque_Nm": 0.2, "viscous_Nm_s_per_rad": 0.001},
        "reconfiguration": {"coulomb_torque_Nm": 0.25, "viscous_Nm_s_per_rad": 2e-4},
        "inertia": {"input_inertia_kg_m2": 0.02, "load_inertia_kg_m2": 0.001},
    }
    p, prov = rig_from_fits(base, doc, source="hand.json")
    assert p.input_friction.coulomb_torque_Nm == 0.41 and p.output_friction.viscous_Nm_s_per_rad == 0.001
    assert p.drive_train.flywheel_inertia_kg_m2 == 0.02
    assert p.drive_train.load_inertia_kg_m2 == pytest.approx(0.001 - base.drive_train.fixed_hemisphere_inertia_kg_m2)
    scale = 1 + m.contact_force_angle_gain * math.sin(base.motor_to_sphere.sphere_angle_at_motor_zero_rad)
    assert p.reconfiguration.lugre_coulomb_torque_Nm == pytest.approx((0.25 - m.motor_coulomb_torque_Nm) * N / scale)
    assert p.reconfiguration.lugre_static_torque_Nm / p.reconfiguration.lugre_coulomb_torque_Nm == pytest.approx(
        m.lugre_static_torque_Nm / m.lugre_coulomb_torque_Nm)
    assert p.reconfiguration.lugre_viscous_Nm_s_per_rad == pytest.approx((2e-4 - m.motor_viscous_Nm_s_per_rad) * N**2)
    assert prov["input_friction.coulomb_torque_Nm"]["source"] == "fit"
    assert "hand.json" in prov["drive_train.flywheel_inertia_kg_m2"]["detail"]
    assert "input_friction.stribeck_torque_Nm" not in prov  # not identified: stays the base's
    assert p.input_friction.stribeck_torque_Nm == base.input_friction.stribeck_torque_Nm


@pytest.mark.slow
# six evaluations bound the test's time; the asserts below judge the result, converged or not
@pytest.mark.filterwarnings("ignore:calibration. least squares did not converge")
def test_calibration_from_a_base_40_percent_off(identified, tmp_path):
    """Smaller version of the acceptance: from friction and backlash 40 % off, the calibrated
    rig has the as-built friction within 3 %, a loop closer to the measured one, and its
    uncompensated CPA reproduces the as-built zero-phase ratio and flywheel run-down."""
    truth = load_rig_params("as-built")
    base = _off_base(tmp_path)
    # replay noise seed differs from the datasets' (4): the fit must not rely on identical noise
    res = calibrate_rig(base, identified.friction, [identified.sweep], keys=(BACKLASH, LUGRE), seed=9, max_nfev=6)
    p = res.params
    for table in ("input_friction", "output_friction"):
        for key in ("coulomb_torque_Nm", "viscous_Nm_s_per_rad"):
            assert rig_value(p, f"{table}.{key}") == pytest.approx(rig_value(truth, f"{table}.{key}"), rel=0.03)
    r = next(iter(res.residuals.values()))
    assert r["rms_final_rad"] < 0.5 * r["rms_start_rad"]
    start_err = abs(res.calibrated[BACKLASH]["start"] - truth.reconfiguration.gearbox_backlash_rad)
    assert abs(p.reconfiguration.gearbox_backlash_rad - truth.reconfiguration.gearbox_backlash_rad) < 0.5 * start_err
    assert res.provenance[BACKLASH]["source"] == "calibration"
    assert res.provenance["input_friction.coulomb_torque_Nm"]["source"] == "fit"
    assert res.provenance["reconfiguration.belt_stiffness_N_per_m"]["source"] == "base"

    rig_path, side = write_calibration(res, tmp_path / "calibrated.toml")
    assert load_rig_params(rig_path).to_dict() == p.to_dict()
    text = (tmp_path / "calibrated.toml").read_text()
    assert "loop residual" in text and "# calibration:" in text and "# fit:" in text and "# base:" in text
    assert json.loads((tmp_path / "calibrated.calibration.json").read_text())["calibrated"][BACKLASH]["final"] == \
        p.reconfiguration.gearbox_backlash_rad

    # the uncompensated CPA of the calibrated rig against the as-built one (short motion phase)
    from dhcvt.validation.runs import ValidationRun, run_validation

    runs = [ValidationRun("cpa-off", "cpa", (("motion_time_s", 3.0),))]
    comp = tmp_path / "unused.json"
    comp.write_text("{}")
    m_cal = run_validation(tmp_path / "v-cal", compensator=comp, rig=rig_path, seed=2, runs=runs, progress=False,
                           figures=False, truth_channels=()).metrics["cpa-off"]
    m_true = run_validation(tmp_path / "v-true", compensator=comp, rig="as-built", seed=2, runs=runs, progress=False,
                            figures=False, truth_channels=()).metrics["cpa-off"]
    m_base = run_validation(tmp_path / "v-base", compensator=comp, rig=base, seed=2, runs=runs, progress=False,
                            figures=False, truth_channels=()).metrics["cpa-off"]
    assert abs(m_cal["zero_phase_effective_ratio"] - m_true["zero_phase_effective_ratio"]) <= 0.02
    assert m_cal["flywheel_run_down_s"] == pytest.approx(m_true["flywheel_run_down_s"], rel=0.10)
    # and the base itself would not have passed (the check can fail)
    assert abs(m_base["flywheel_run_down_s"] / m_true["flywheel_run_down_s"] - 1) > 0.10


def test_cli_calibrate_without_fit_keys_and_errors(identified, tmp_path, capsys):
    out = tmp_path / "rig.toml"
    assert main(["calibrate", "--rig", "as-built", str(identified.friction), "--fit-key", "none",
                 "--out", str(out)]) == 0
    p = load_rig_params(out)
    fit = json.loads(identified.friction.read_text())
    assert p.input_friction.coulomb_torque_Nm == fit["input"]["coulomb_torque_Nm"]
    capsys.readouterr()
    assert main(["calibrate", "--rig", "as-built", str(identified.friction), "--out", str(out)]) == 1
    assert "no sweep/minor-loops dataset" in capsys.readouterr().err
    assert main(["calibrate", "--rig", "as-built", str(identified.friction), str(identified.sweep),
                 "--fit-key", "reconfiguration.backlash", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "reconfiguration.backlash" in err and len(err.strip().splitlines()) == 1
