"""Hysteresis identification from simulator datasets (hysteresis part of identification).

Data come through the encoders of the simulated `as-built` rig (minor-loops and sweep plans);
the fit never sees a ``truth_`` column. The tests compare the fitted model against the
simulator's true sphere angle on the held-out sweep.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import MINOR_LOOPS_SHORT

from dhcvt.cli import main
from dhcvt.datasets.dataset import read_dataset
from dhcvt.hysteresis import load_compensator
from dhcvt.ident.encoder import counts_to_angle_rad
from dhcvt.ident.errors import IdentificationError, InvalidParameterError
from dhcvt.ident.hysteresis_fit import fit_hysteresis_datasets, hysteresis_record

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def records(sim_dataset):
    return sim_dataset("minor-loops", **MINOR_LOOPS_SHORT), sim_dataset("sweep")


def _loop_half_width_rad(motor_rad: np.ndarray, sphere_rad: np.ndarray, at_motor_rad: float) -> float:
    """Half the vertical distance between the rising and falling branches at one motor angle.

    Only samples after the first reversal count (before it the mechanism leaves its virgin
    state, which lies inside the loop).
    """
    first_turn = min(int(np.argmin(motor_rad)), int(np.argmax(motor_rad)))
    motor_rad, sphere_rad = motor_rad[first_turn:], sphere_rad[first_turn:]
    # direction from the motor angle over ±0.1 s (single-sample differences are encoder noise)
    v = np.zeros_like(motor_rad)
    v[100:-100] = motor_rad[200:] - motor_rad[:-200]
    values = []
    for sign in (1, -1):
        m = sign * v > 0.1
        order = np.argsort(motor_rad[m])
        values.append(np.interp(at_motor_rad, motor_rad[m][order], sphere_rad[m][order]))
    return abs(values[0] - values[1]) / 2


def test_fit_matches_the_true_sphere_angle_on_a_held_out_sweep(records, tmp_path):
    ml, sweep = records
    out = tmp_path / "comp.json"
    default = fit_hysteresis_datasets([ml, sweep], tmp_path / "loo.json", figures=False)
    assert default.holdout_source.startswith("leave one experiment out (2 experiments)")
    assert [f["label"] for f in default.to_dict()["selection"]["held_out"]] == [str(ml), str(sweep)]
    # the requirement is about the sweep held out: choose on it alone
    result = fit_hysteresis_datasets([ml, sweep], out, holdout=sweep)
    assert result.holdout_source == str(sweep)
    doc = load_compensator(out)
    ds = read_dataset(sweep)
    motor = counts_to_angle_rad(ds.data["motor_counts"].to_numpy(), ds.counts_per_rev("motor"), ds.counter_bits("motor"))
    truth = ds.data["truth_sphere_angle_rad"].to_numpy()
    half_width = _loop_half_width_rad(motor, truth, 0.0)
    # DESIGN §3: the as-built loop is ≈1.7–1.9° wide (half) at r = 0.
    assert np.degrees(half_width) == pytest.approx(1.8, abs=0.3)
    err = doc.predict(motor) - truth
    rms = float(np.sqrt(np.mean(err**2)))
    # requirement: RMS error on a held-out sweep ≤ 5 % of the uncompensated loop half-width.
    assert rms <= 0.05 * half_width, (np.degrees(rms), np.degrees(half_width))
    # the document records where its data came from, with checksums
    sources = doc.provenance["sources"]
    assert [s["path"] for s in sources] == [str(ml), str(sweep)]
    assert all(len(s["sha256"]) == 64 for s in sources)
    assert (tmp_path / "comp-loop.png").stat().st_size > 10_000


def test_record_uses_encoders_only(records):
    ml, _ = records
    ds = read_dataset(ml)
    rec = hysteresis_record(ds)
    # same record when every truth column is gone
    rec2 = hysteresis_record(ds.without_truth())
    np.testing.assert_array_equal(rec.sphere_angle_rad, rec2.sphere_angle_rad)
    # measured sphere angle (encoder ratio, inverse eq. 5.1) vs the truth at the kept samples
    i = np.searchsorted(ds.data["t_s"].to_numpy(), rec.t_s)
    np.testing.assert_allclose(ds.data["t_s"].to_numpy()[i], rec.t_s)
    err = rec.sphere_angle_rad - ds.data["truth_sphere_angle_rad"].to_numpy()[i]
    assert rec.n_pairs > 1000
    # 0.05° RMS is the identification bound for static points; moving samples at 10 ms spacing get 0.1°.
    assert np.degrees(np.sqrt(np.mean(err**2))) < 0.1


def test_bad_inputs_are_named(records, sim_dataset, tmp_path):
    ml, sweep = records
    with pytest.raises(InvalidParameterError, match="no dataset"):
        fit_hysteresis_datasets([], tmp_path / "c.json")
    with pytest.raises(InvalidParameterError, match="single dataset blocks of it are held out"):
        fit_hysteresis_datasets([ml], tmp_path / "c.json", holdout=ml)
    with pytest.raises(InvalidParameterError, match="holdout"):
        fit_hysteresis_datasets([ml, sweep], tmp_path / "c.json", holdout=tmp_path)
    spin = sim_dataset("spin-down", truth=(), speeds_rad_per_s=(20.0,))
    with pytest.raises(IdentificationError, match="spin-down"):
        hysteresis_record(read_dataset(spin))


def test_cli_fits_datasets(records, tmp_path, capsys):
    ml, sweep = records
    out = tmp_path / "cli.json"
    assert main(["fit", "hysteresis", str(ml), str(sweep), "--out", str(out), "--model", "pi",
                 "--n-operators", "16"]) == 0
    doc = load_compensator(out)
    assert doc.provenance["holdout"].startswith("leave one experiment out")
    assert type(doc.model).__name__ == "PIParameters"
    assert json.loads(out.read_text())["provenance"]["selection"]["chosen"].startswith("pi(n_operators=16")
