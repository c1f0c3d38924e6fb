"""Compensator document: round trip, golden files, and what the loader rejects."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dhcvt import hysteresis as H
from dhcvt.hysteresis.parameters import PIParameters

GOLDEN = Path(__file__).parent / "golden"


def test_golden_pi_file_keeps_loading_and_gives_worked_example():
    doc = H.load_compensator(GOLDEN / "compensator_v1_pi.json")
    assert doc.model == PIParameters(thresholds=(0.0, 1.0), weights=(1.0, 1.0))
    assert doc.inverse.parameters.weights == (1.0, -0.5)
    assert (doc.input_name, doc.input_unit, doc.output_name, doc.output_unit) == ("motor_angle_rad", "rad", "sphere_angle_rad", "rad")
    assert doc.valid_input_range == (-10.0, 10.0)
    # worked example (STYLE.md): outputs [0, 1, 3, 5, 4, 3, 1] from input 0..3..0
    assert doc.predict([0.0, 1.0, 2.0, 3.0, 2.0, 1.0, 0.0]).tolist() == [0.0, 1.0, 3.0, 5.0, 4.0, 3.0, 1.0]
    comp = doc.compensator(initial_input=0.0)
    assert [comp.step(v) for v in (1.0, 3.0, 5.0, 4.0, 3.0, 1.0)] == [1.0, 2.0, 3.0, 2.0, 1.0, 0.0]


def test_golden_modified_file_keeps_loading_and_matches_recorded_outputs():
    doc = H.load_compensator(GOLDEN / "compensator_v1_modified.json")
    ref = json.loads((GOLDEN / "compensator_v1_modified_reference.json").read_text())
    y = doc.predict(ref["input"])
    # first value by hand: virgin at u = 0, stops 0; g = 1.5*(-0.5) + 1.25*0 + 1.75*0.5 = 0.125; + offset 0.5
    assert y[0] == 0.625
    np.testing.assert_allclose(y, ref["forward_output"], rtol=0, atol=1e-14)
    u_back = doc.predict_inverse(y, initial_state=doc.model.virgin_state(ref["input"][0]))
    np.testing.assert_allclose(u_back, ref["input"], rtol=0, atol=1e-9)
    assert doc.fit_metrics is not None and doc.fit_metrics.n_samples == 1000
    assert doc.inverse.tolerance == 1e-12


def _fitted(rng):
    t = np.linspace(0, 1, 4000)
    u = 3 * np.sin(2 * np.pi * 4 * t) * (1 - 0.6 * t)
    truth = PIParameters(thresholds=(0.0, 0.5, 1.0), weights=(1.0, 0.4, 0.2), offset=0.1)
    y = truth.evaluate(u, truth.virgin_state(u[0])) + rng.normal(0, 1e-3, u.size)
    return u, y


@pytest.mark.parametrize("cls", [H.PrandtlIshlinskii, H.ModifiedPrandtlIshlinskii])
def test_round_trip_gives_identical_outputs(tmp_path, rng, cls):
    u, y = _fitted(rng)
    model = cls(n_operators=6).fit(u, y)
    path = tmp_path / "comp.json"
    saved = H.save_compensator(
        path, model, input_name="u_rad", input_unit="rad", output_name="y_rad", output_unit="rad",
        provenance={"sources": [{"path": "mem", "sha256": "ab" * 32}]},
    )
    doc = H.load_compensator(path)
    assert doc.model == model.parameters_
    np.testing.assert_array_equal(doc.predict(u), model.predict(u))
    targets = model.predict(u)[:500]
    c1, c2 = saved.compensator(), doc.compensator()
    np.testing.assert_array_equal(c1.apply(targets), c2.apply(targets))
    assert doc.valid_input_range == model.input_range_
    assert doc.fit_metrics == model.fit_metrics_
    prov = doc.provenance
    assert prov["sources"][0]["sha256"] == "ab" * 32
    assert prov["software"] == "dhcvt" and prov["software_version"] and prov["created_utc"].endswith("Z")


def _doc(tmp_path) -> dict:
    path = tmp_path / "c.json"
    H.save_compensator(
        path, PIParameters((0.0, 1.0), (1.0, 1.0)), input_name="u", input_unit="1", output_name="y", output_unit="1", valid_input_range=(-1.0, 1.0)
    )
    return json.loads(path.read_text())


def _write(tmp_path, data, raw: str | None = None) -> Path:
    path = tmp_path / "bad.json"
    path.write_text(raw if raw is not None else json.dumps(data))
    return path


def test_loader_rejects_unknown_version(tmp_path):
    data = _doc(tmp_path)
    data["schema_version"] = 4  # version 3 exists since the documents record the experiments' initial state
    with pytest.raises(H.CompensatorFormatError, match="schema_version 4 not supported"):
        H.load_compensator(_write(tmp_path, data))


def test_loader_rejects_unknown_schema(tmp_path):
    data = _doc(tmp_path)
    data["schema"] = "something.else"
    with pytest.raises(H.CompensatorFormatError, match="schema 'something.else' unknown"):
        H.load_compensator(_write(tmp_path, data))


@pytest.mark.parametrize("key", ["model", "inverse", "valid_input_range", "provenance", "fit_metrics", "input"])
def test_loader_names_missing_top_level_key(tmp_path, key):
    data = _doc(tmp_path)
    del data[key]
    with pytest.raises(H.CompensatorFormatError, match=f"'{key}' missing"):
        H.load_compensator(_write(tmp_path, data))


def test_loader_names_missing_nested_key(tmp_path):
    data = _doc(tmp_path)
    del data["provenance"]["software_version"]
    with pytest.raises(H.CompensatorFormatError, match="provenance.software_version"):
        H.load_compensator(_write(tmp_path, data))


def test_loader_rejects_non_finite(tmp_path):
    text = json.dumps(_doc(tmp_path)).replace('"offset": 0.0', '"offset": NaN', 1)
    with pytest.raises(H.CompensatorFormatError, match="non-finite"):
        H.load_compensator(_write(tmp_path, None, raw=text))


def test_loader_rejects_non_invertible_model(tmp_path):
    data = _doc(tmp_path)
    data["model"]["parameters"]["weights"] = [1.0, -1.0]
    with pytest.raises(H.CompensatorFormatError, match="not invertible"):
        H.load_compensator(_write(tmp_path, data))


def test_loader_rejects_inverse_inconsistent_with_model(tmp_path):
    data = _doc(tmp_path)
    data["inverse"]["parameters"]["weights"] = [1.0, -0.4]
    with pytest.raises(H.CompensatorFormatError, match="do not match the analytic inverse"):
        H.load_compensator(_write(tmp_path, data))


def test_loader_rejects_bad_range_and_types(tmp_path):
    data = _doc(tmp_path)
    data["valid_input_range"] = [1.0, -1.0]
    with pytest.raises(H.CompensatorFormatError, match="valid_input_range"):
        H.load_compensator(_write(tmp_path, data))
    data = _doc(tmp_path)
    data["input"]["unit"] = 3
    with pytest.raises(H.CompensatorFormatError, match="input.unit"):
        H.load_compensator(_write(tmp_path, data))


def test_loader_rejects_invalid_json(tmp_path):
    with pytest.raises(H.CompensatorFormatError, match="not valid JSON"):
        H.load_compensator(_write(tmp_path, None, raw="{nope"))


def test_save_needs_range_for_bare_parameters(tmp_path):
    with pytest.raises(H.InvalidParameterError, match="valid_input_range"):
        H.save_compensator(tmp_path / "x.json", PIParameters((0.0,), (1.0,)), input_name="u", input_unit="1", output_name="y", output_unit="1")


@pytest.mark.parametrize("name", ["generalized", "kp"])
def test_golden_v2_files_keep_loading_and_match_recorded_outputs(name):
    """Schema version 2 (generalized PI, KP Preisach): the files written when it was introduced
    keep loading and give the recorded outputs; the first values by hand."""
    import math

    doc = H.load_compensator(GOLDEN / f"compensator_v2_{name}.json")
    ref = json.loads((GOLDEN / f"compensator_v2_{name}_reference.json").read_text())
    y = doc.predict(ref["input"])
    if name == "generalized":
        # virgin at u = 0: gamma(0) = 0, play 0 -> y = 0.5; u = 0.25: gamma = tanh(0.125), play still 0
        assert y[0] == 0.5 and math.isclose(y[1], 0.5 + math.tanh(0.125), rel_tol=0, abs_tol=1e-15)
        assert doc.inverse.kind == "analytic"
    else:
        # u = 0: 0.5*0 + 1*clip(0, 0, .5) + 2*clip(0, .25, .75) + 3*clip(0, .5, .5) = 2.0
        # u = 0.125: 0.0625 + 0.125 + 2*0.25 + 1.5 = 2.1875
        assert y[0] == 2.0 and y[1] == 2.1875
        assert doc.inverse.kind == "bracketing"
    np.testing.assert_allclose(y, ref["forward_output"], rtol=0, atol=1e-14)
    u_back = doc.predict_inverse(y, initial_state=doc.model.virgin_state(ref["input"][0]))
    np.testing.assert_allclose(u_back, ref["input"], rtol=0, atol=1e-9)
