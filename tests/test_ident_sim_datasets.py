"""Identification on simulator datasets (acceptance of the friction and ratio parts).

Datasets come from the simulator (``acquisition``: ``SimRig`` with the shipped ``as-built``
parameters, the ``spin-down``, ``friction-sweep`` and ``staircase`` plans, the in-memory driver)
and are written and read through the dataset format; identification gets them without the
``truth_`` columns. Reference values: the rig parameter file (``acquisition/rigs/as-built.toml``)
and, for the tests only, the simulator's ``truth_`` channels.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dhcvt.datasets.dataset import read_dataset, write_dataset
from dhcvt.ident.friction import fit_friction
from dhcvt.ident.ratio import staircase_steady_states

pytestmark = pytest.mark.slow


def _run(tmp_path, plan_name, **options):
    from dhcvt.acquisition.backends import make_rig
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.plans.driver import drive_plan

    rig = make_rig("sim", rig="as-built", seed=3)
    plan = make_plan(plan_name, **options)
    frame = drive_plan(rig, plan)
    path = tmp_path / plan_name
    enc = {name: (spec.counts_per_rev, spec.counter_bits) for name, spec in rig.encoders.items()}
    write_dataset(path, frame, experiment=plan_name, parameters={}, encoders=enc, backend="sim",
                  rig_parameters=rig.parameters.to_dict())
    return read_dataset(path), rig.parameters.to_dict()


@pytest.fixture(scope="module")
def spin_down(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("sim"), "spin-down", ratios=(0.0, 1.5, -1.5))


def test_input_and_output_friction_from_simulated_spin_downs(spin_down):
    ds, params = spin_down
    res = fit_friction([ds.without_truth()])
    fi, fo = params["input_friction"], params["output_friction"]
    # requirement: input within 5% (goal 2%); output Coulomb within 15%. Measured: < 0.1% and < 0.5%.
    assert res.input.coulomb_torque_Nm == pytest.approx(fi["coulomb_torque_Nm"], rel=0.02)
    assert res.input.viscous_Nm_s_per_rad == pytest.approx(fi["viscous_Nm_s_per_rad"], rel=0.02)
    assert res.output.coulomb_torque_Nm == pytest.approx(fo["coulomb_torque_Nm"], rel=0.15)
    assert res.output.viscous_Nm_s_per_rad == pytest.approx(fo["viscous_Nm_s_per_rad"], rel=0.3)
    # inverse dynamics on the rig: inertias from the drill spin-ups (measured: −0.1% and +1%)
    dt = params["drive_train"]
    assert res.inertia.input_inertia_kg_m2 == pytest.approx(dt["flywheel_inertia_kg_m2"], rel=0.01)
    j_load = dt["load_inertia_kg_m2"] + dt["fixed_hemisphere_inertia_kg_m2"]
    assert res.inertia.load_inertia_kg_m2 == pytest.approx(j_load, rel=0.1)
    # the measured ratio of each coast agrees with the simulator's true ratio
    t = ds.data["t_s"].to_numpy()
    th_f = ds.data["truth_flywheel_angle_rad"].to_numpy()
    th_l = ds.data["truth_load_angle_rad"].to_numpy()
    for c in res.coast_downs:
        i, j = np.searchsorted(t, [c.t_start_s, c.t_end_s])
        assert c.ratio == pytest.approx(float((th_l[j] - th_l[i]) / (th_f[j] - th_f[i])), abs=2e-3)


def test_reconfiguration_friction_from_simulated_sweeps(tmp_path):
    ds, params = _run(tmp_path, "friction-sweep", velocities_rad_per_s=(8.0, 32.0), ratio_low=-1.5,
                      ratio_high=1.5)
    res = fit_friction([ds.without_truth()])
    rc = params["reconfiguration"]
    n = params["motor_to_sphere"]["reduction"]
    # The simulator's Coulomb level at the motor: LuGre F_c scaled by (1 + a·sin φ) averaged over
    # the swept stroke, reflected through the reduction, plus the motor's own Coulomb friction.
    phi0 = params["motor_to_sphere"]["sphere_angle_at_motor_zero_rad"]
    cmd = ds.data["motor_angle_cmd_rad"].to_numpy()
    moving = np.abs(ds.data["motor_velocity_cmd_rad_per_s"].to_numpy()) > 0
    scale = 1.0 + rc["contact_force_angle_gain"] * np.mean(np.sin(phi0 + cmd[moving] / n))
    nominal = rc["lugre_coulomb_torque_Nm"] * scale / n + rc["motor_coulomb_torque_Nm"]
    # requirement: within 10% (measured: 0.2%). Skipping the wind-up after each reversal matters:
    # with a fixed 5 rad skip the estimate was 14% low.
    assert res.reconfiguration.coulomb_torque_Nm == pytest.approx(nominal, rel=0.10)
    # viscous: LuGre σ2/N² + the motor's viscous term (measured within 5%)
    viscous = rc["lugre_viscous_Nm_s_per_rad"] / n**2 + rc["motor_viscous_Nm_s_per_rad"]
    assert res.reconfiguration.viscous_Nm_s_per_rad == pytest.approx(viscous, rel=0.5)
    assert len(res.sweep_levels) == 2


def test_sphere_angle_from_simulated_staircase(tmp_path):
    ds, _ = _run(tmp_path, "staircase", ratio_min=-0.5, ratio_max=0.5, step=0.5, init_time_s=3.0)
    tab = staircase_steady_states(ds.without_truth())
    assert len(tab) >= 4
    t = ds.data["t_s"].to_numpy()
    phi = ds.data["truth_sphere_angle_rad"].to_numpy()
    err = [row.sphere_angle_rad - phi[(t >= row.t_start_s) & (t <= row.t_end_s)].mean() for row in tab.itertuples()]
    # requirement: 0.05° RMS on the staircase steady states (measured ≈ 0.0005°)
    assert math.degrees(math.sqrt(float(np.mean(np.square(err))))) < 0.05
