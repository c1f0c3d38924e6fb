"""Rig files written back (dotted keys, TOML with comments) and rigs drawn within tolerances."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from dhcvt.acquisition.errors import RigParameterError
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.validation.rig_file import (
    numeric_rig_keys,
    replace_rig_values,
    rig_toml_text,
    rig_value,
    write_rig_toml,
)
from dhcvt.validation.rig_sampling import Tolerance, rig_factors, sampled_rig


def test_written_rig_file_loads_back_identical_with_comments(tmp_path):
    p = load_rig_params("as-simulated")
    path = write_rig_toml(tmp_path / "r.toml", p, header="a header\nsecond line",
                          comments={"output_friction.viscous_Nm_s_per_rad": "fit: somewhere"})
    q = load_rig_params(path)
    assert q.to_dict() == p.to_dict()
    text = (tmp_path / "r.toml").read_text()
    assert text.startswith("# a header\n# second line")
    line = next(ln for ln in text.splitlines() if ln.startswith("viscous_Nm_s_per_rad") and "fit:" in ln)
    assert "# fit: somewhere" in line


def test_replace_validates_and_names_the_key():
    p = load_rig_params("as-built")
    q = replace_rig_values(p, {"input_friction.coulomb_torque_Nm": 0.5, "control_period_s": 0.002})
    assert q.input_friction.coulomb_torque_Nm == 0.5 and q.control_period_s == 0.002
    assert p.input_friction.coulomb_torque_Nm == 0.3  # frozen original untouched
    with pytest.raises(RigParameterError, match="input_friction.coulomb_torque_Nm"):
        replace_rig_values(p, {"input_friction.coulomb_torque_Nm": -1.0})
    with pytest.raises(RigParameterError, match="'drive_train.flywheel_inertia'.*flywheel_inertia_kg_m2"):
        rig_value(p, "drive_train.flywheel_inertia")
    with pytest.raises(RigParameterError, match="TABLE one of"):
        rig_value(p, "encoders.load.counts_per_rev")
    assert "reconfiguration.gearbox_backlash_rad" in numeric_rig_keys(p)
    assert "reconfiguration.belt_rigid" not in numeric_rig_keys(p)  # a bool is no tolerance target


def test_written_floats_keep_every_digit():
    p = replace_rig_values(load_rig_params("as-built"), {"reconfiguration.gearbox_backlash_rad": 1 / 3 * 0.1})
    doc = tomllib.loads(rig_toml_text(p))
    assert doc["reconfiguration"]["gearbox_backlash_rad"] == 1 / 3 * 0.1


@pytest.mark.parametrize("text,key,fraction", [
    ("input_friction.coulomb_torque_Nm=±30%", "input_friction.coulomb_torque_Nm", 0.3),
    ("reconfiguration.gearbox_backlash_rad = +-12.5 %", "reconfiguration.gearbox_backlash_rad", 0.125),
])
def test_tolerance_parse(text, key, fraction):
    t = Tolerance.parse(text)
    assert (t.key, t.fraction) == (key, pytest.approx(fraction))


@pytest.mark.parametrize("bad", ["a=30%", "a=±30", "=±3%", "a=±150%", "a=±0%"])
def test_tolerance_parse_rejects(bad):
    with pytest.raises(InvalidParameterError):
        Tolerance.parse(bad)


def test_factors_depend_only_on_seed_and_index_and_stay_within_tolerance():
    tols = [Tolerance("a", 0.3), Tolerance("b", 0.2)]
    for dist in ("uniform", "normal"):
        f = np.array([rig_factors(tols, i, seed=11, distribution=dist)[0] for i in range(400)])
        assert np.all(np.abs(f - 1) <= np.array([0.3, 0.2]) + 1e-12)
        again = rig_factors(tols, 123, seed=11, distribution=dist)
        assert np.array_equal(again[0], f[123])
        assert not np.array_equal(rig_factors(tols, 123, seed=12, distribution=dist)[0], f[123])
    uni = np.array([rig_factors(tols, i, seed=11)[0][0] for i in range(400)])
    nor = np.array([rig_factors(tols, i, seed=11, distribution="normal")[0][0] for i in range(400)])
    # uniform on ±0.3: std 0.3/sqrt(3) = 0.173; normal with sigma 0.15 clipped at 2 sigma: ≈ 0.132
    assert np.std(uni) == pytest.approx(0.3 / math.sqrt(3), rel=0.15)
    assert np.std(nor) == pytest.approx(0.132, rel=0.15)
    seeds = {rig_factors(tols, i, seed=11)[1] for i in range(50)}
    assert len(seeds) == 50


def test_sampled_rig_multiplies_the_nominal_values():
    p = load_rig_params("as-built")
    tols = [Tolerance("reconfiguration.gearbox_backlash_rad", 0.2), Tolerance("input_friction.viscous_Nm_s_per_rad", 0.3)]
    q = sampled_rig(p, tols, [1.1, 0.8], name="rig-x")
    assert q.reconfiguration.gearbox_backlash_rad == pytest.approx(0.033)
    assert q.input_friction.viscous_Nm_s_per_rad == pytest.approx(0.0032)
    assert q.name == "rig-x" and "x1.1000" in q.description
    assert q.output_friction == p.output_friction
