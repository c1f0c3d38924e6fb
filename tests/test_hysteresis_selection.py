"""Model choice: held-out RMS *and* max error decide; a smaller model only when both are within
tolerance of the reference."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from dhcvt import hysteresis as H
from dhcvt.cli import main
from dhcvt.hysteresis.selection import CandidateResult, _choose, _materialise


def result(label: str, n_par: int, rmse: float, max_err: float) -> CandidateResult:
    return CandidateResult(H.Candidate("pi", (("n_operators", n_par),)), n_par, rmse, rmse, max_err, 99.0, rmse, max_err)


def test_smaller_model_only_when_both_errors_are_within_tolerance():
    big = result("big", 500, 1.0, 3.0)
    small_good = result("small", 10, 1.04, 3.2)  # RMSE +4 %, max +6.7 %: both within (5 %, 10 %)
    small_spiky = result("spiky", 5, 1.01, 9.0)  # RMSE fine, worst case 3x: not acceptable
    chosen, ref = _choose([big, small_spiky, small_good], parsimony=0.05, max_error_parsimony=0.1)
    assert (ref, chosen) == (0, 2)
    chosen, ref = _choose([big, small_spiky], parsimony=0.05, max_error_parsimony=0.1)
    assert (ref, chosen) == (0, 0)


def test_reference_balances_rms_and_max_error():
    """The best RMS alone does not win when its worst case is far off."""
    low_rms_spiky = result("a", 50, 0.9, 5.0)
    balanced = result("b", 60, 1.0, 2.0)
    chosen, ref = _choose([low_rms_spiky, balanced], parsimony=0.05, max_error_parsimony=0.1)
    assert ref == 1 and chosen == 1


def test_default_candidates_cover_every_family():
    kinds = [c.kind for c in H.default_candidates()]
    assert set(kinds) == {"pi", "modified-pi", "generalized-pi", "preisach"}
    for c in H.default_candidates((8, 16)):
        _materialise(c, 2.0).build()  # every option is a valid keyword of its estimator


def test_cli_auto_reports_rms_and_max_error_on_terminal_and_in_json(tmp_path, rng, capsys):
    t = np.linspace(0.0, 1.0, 4000)
    u = 40.0 * (1 - 0.7 * t) * np.sin(2 * np.pi * 5 * t)
    g = H.Envelope("tanh", (30.0, 0.03, 0.2, 0.0))
    truth = H.GeneralizedPIParameters(g, g, (0.0, 2.0, 5.0), (0.01, 0.006, 0.004))
    y = truth.evaluate(u, truth.virgin_state(u[0])) + rng.normal(0, 1e-5, u.size)
    path = tmp_path / "loop.csv"
    pd.DataFrame({"drive_V": u, "position_um": y}).to_csv(path, index=False)
    out = tmp_path / "comp.json"
    assert main(["fit", "hysteresis", "--csv", str(path), "--input-col", "drive_V", "--output-col", "position_um",
                 "--n-operators", "8", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "RMS" in text and "max" in text and "* " in text
    prov = json.loads(out.read_text())["provenance"]
    cands = prov["selection"]["candidates"]
    assert {c["kind"] for c in cands} == {"pi", "modified-pi", "generalized-pi", "preisach"}
    assert all(c["holdout_max_abs_error"] >= c["holdout_rmse"] > 0 for c in cands)
    assert prov["selection"]["chosen"] in [c["label"] for c in cands]


@pytest.mark.parametrize("model, type_", [("preisach", "krasnoselskii-pokrovskii"), ("generalized-pi", "generalized-prandtl-ishlinskii")])
def test_cli_fits_each_new_family(tmp_path, rng, model, type_):
    t = np.linspace(0.0, 1.0, 3000)
    u = 40.0 * (1 - 0.7 * t) * np.sin(2 * np.pi * 5 * t)
    pi = H.PIParameters((0.0, 2.0, 5.0), (0.01, 0.006, 0.004))
    y = pi.evaluate(u, pi.virgin_state(u[0])) + rng.normal(0, 1e-5, u.size)
    path = tmp_path / "loop.csv"
    pd.DataFrame({"drive_V": u, "position_um": y}).to_csv(path, index=False)
    out = tmp_path / "comp.json"
    assert main(["fit", "hysteresis", "--csv", str(path), "--input-col", "drive_V", "--output-col", "position_um",
                 "--model", model, "--n-operators", "12", "--out", str(out)]) == 0
    doc = H.load_compensator(out)
    assert doc.model.model_type == type_ and json.loads(out.read_text())["schema_version"] == 2
    assert doc.fit_metrics.rmse_percent_of_span < 0.5
    assert main(["export", str(out), "--c", str(tmp_path / "c")]) == 0
