"""Acceptance, load tracking: the compensated, friction-fed-forward CPA run on ``as-built``.

Everything the controller uses is identified here from short simulated datasets, encoder data
only (``truth_`` columns dropped by the fitting functions): the hysteresis compensator (modified
Prandtl–Ishlinskii, motor angle → sphere angle) from a ``minor-loops`` and a ``sweep`` run, the
input and output friction from ``spin-down`` runs at two ratios. The CPA run is then scored by
the lead's :func:`ident.validation_metrics.cpa_metrics` on its dataset.

Bounds (validation acceptance): controllable motion ≥ 20 s, tracking RMS ≤ 2 mrad, max well under the
20 mrad limit; the values this pipeline measured are in the assertion comments.
"""

from __future__ import annotations

import warnings

import pytest

from dhcvt.acquisition.plans import make_plan
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.run_loop import run_plan
from dhcvt.acquisition.sim import SimRig
from dhcvt.datasets.dataset import read_dataset
from dhcvt.ident.friction import fit_friction_datasets
from dhcvt.ident.hysteresis_fit import fit_hysteresis_datasets
from dhcvt.ident.validation_metrics import cpa_metrics


def _acquire(tmp_path, name, plan_name, seed, **options):
    out = tmp_path / name
    run_plan(SimRig(load_rig_params("as-built"), seed=seed), make_plan(plan_name, **options), out)
    return out


@pytest.mark.slow
def test_compensated_cpa_tracks_within_2_mrad_as_built(tmp_path):
    ml = _acquire(tmp_path, "ml", "minor-loops", 11, init_time_s=2.0, centres=(0.0,), amplitudes=(1.5, 0.8, 0.3),
                  rate_per_s=0.5, forc_count=0, flywheel_speed_rad_per_s=20.0, settle_s=0.5)
    sweep = _acquire(tmp_path, "sweep", "sweep", 12, init_time_s=2.0, ratio_min=-1.5, ratio_max=1.5, rate_per_s=0.5,
                     n_cycles=1, flywheel_speed_rad_per_s=20.0, settle_s=0.5)
    sd = _acquire(tmp_path, "sd", "spin-down", 13, speeds_rad_per_s=(36.65,), ratios=(0.0, 1.5))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit_hysteresis_datasets([ml, sweep], tmp_path / "comp.json", model="modified-pi", n_operators=(8,),
                                figures=False)
        fit_friction_datasets([sd], tmp_path / "friction.json", figures=False)

    run = tmp_path / "cpa"
    options = dict(input_friction=str(tmp_path / "friction.json"), motion_time_s=20.0)
    run_plan(SimRig(load_rig_params("as-built"), seed=0),
             make_plan("cpa", compensator=str(tmp_path / "comp.json"), **options), run)
    m = cpa_metrics(read_dataset(run))
    # Zero phase with the compensator: near the commanded 0 (acceptance: |effective ratio| ≤ 0.03).
    assert abs(m["zero_phase_effective_ratio"]) <= 0.03
    # The whole 20 s motion phase stays controllable (|e| ≤ 20 mrad, flywheel above 2 rad/s).
    assert m["motion_end_cause"] == "run-end"
    assert m["controllable_motion_s"] >= 19.9
    # Acceptance: RMS ≤ 2 mrad (measured 1.78 mrad; the load encoder's 3.14 mrad count alone gives
    # ≈0.9 mrad RMS, and its ±1-count hunting ≈1.5 mrad).
    assert m["tracking_rms_rad"] <= 2.0e-3
    # Max well under the 20 mrad limit (measured 10.7 mrad, the start transient and reversals).
    assert m["tracking_max_rad"] <= 15.0e-3
