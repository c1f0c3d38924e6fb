"""Generalized PI model: envelopes, analytic inverse (property test), bracketing inverse for
asymmetric envelopes, fit, JSON round trip and C export."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dhcvt import hysteresis as H
from dhcvt.hysteresis.parameters import PIParameters

CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler on this machine")

U_LO, U_HI = -3.0, 3.0


def tanh_env(a0, a1, a2, a3):
    return H.Envelope("tanh", (a0, a1, a2, a3))


def reversal_path(points, n_per=20):
    out = [np.array([points[0]])]
    for a, b in zip(points[:-1], points[1:], strict=True):
        out.append(np.linspace(a, b, n_per + 1)[1:])
    return np.concatenate(out)


def test_envelope_forms_and_their_inverses():
    g = tanh_env(2.0, 0.5, 0.1, 1.0)
    v = g(np.array([-1.0, 0.0, 2.0]))
    # by hand: 2 tanh(0.5 u + 0.1) + 1
    np.testing.assert_allclose(v, 2.0 * np.tanh(0.5 * np.array([-1.0, 0.0, 2.0]) + 0.1) + 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.inverse(v), [-1.0, 0.0, 2.0], atol=1e-13)
    a = H.Envelope("affine", (2.0, -1.0))
    assert a(1.5) == 2.0 and a.inverse(2.0) == 1.5
    phys = g.in_input_units(10.0, 4.0)
    assert math.isclose(phys(14.0), g(1.0), rel_tol=1e-14)
    for bad in ((0.0, 1.0, 0.0, 0.0), (1.0, -1.0, 0.0, 0.0)):
        with pytest.raises(H.InvalidParameterError, match="strictly increasing"):
            H.Envelope("tanh", bad)
    with pytest.raises(H.InvalidParameterError, match="form"):
        H.Envelope("cubic", (1.0,))


def test_symmetric_model_is_the_classical_pi_of_the_envelope():
    """Al Janaideh, Rakheja & Su 2011: with gamma_l = gamma_r = gamma, S_r[u] = F_r[gamma(u)]."""
    g = tanh_env(1.5, 0.8, -0.2, 0.3)
    p = H.GeneralizedPIParameters(g, g, (0.0, 0.2, 0.5), (1.0, 0.6, 0.3), offset=0.1)
    pi = PIParameters((0.0, 0.2, 0.5), (1.0, 0.6, 0.3), offset=0.1)
    u = reversal_path([0.0, 2.5, -2.0, 1.0, -0.5, 3.0])
    v = g(u)
    np.testing.assert_allclose(p.evaluate(u, p.virgin_state(0.0)), pi.evaluate(v, pi.virgin_state(v[0])), rtol=0, atol=1e-13)


def test_asymmetric_play_follows_its_loading_and_unloading_envelopes():
    gl = H.Envelope("affine", (1.0, 0.0))
    gr = H.Envelope("affine", (2.0, 0.0))  # unloading branch twice as steep
    p = H.GeneralizedPIParameters(gl, gr, (0.0, 0.5), (0.0, 1.0))
    u = np.array([0.0, 1.0, 2.0, 1.5, 1.0, 0.0])
    z = p.virgin_state(0.0)
    y = p.evaluate(u, z)
    # loading: max(u - 0.5, ...) -> 0, 0.5, 1.5; unloading: min(2u + 0.5, 1.5) -> 1.5, 1.5, 0.5
    np.testing.assert_allclose(y, [0.0, 0.5, 1.5, 1.5, 1.5, 0.5])


envelopes = st.builds(
    tanh_env,
    st.floats(0.5, 4.0), st.floats(0.05, 0.6), st.floats(-0.5, 0.5), st.floats(-1.0, 1.0),
) | st.builds(lambda c1, c0: H.Envelope("affine", (c1, c0)), st.floats(0.2, 3.0), st.floats(-1.0, 1.0))


@settings(max_examples=60, deadline=None)
@given(
    envelopes,
    st.lists(st.floats(0.0, 1.0), min_size=2, max_size=6),
    st.floats(0.05, 2.0),
    st.lists(st.floats(U_LO, U_HI), min_size=2, max_size=12),
    st.floats(-5.0, 5.0),
)
def test_analytic_inverse_composed_with_forward_returns_the_target(env, w_rest, w0, points, offset):
    """Property: on random trajectories, H(H^-1(y)) = y and H^-1(H(u)) = u
    to 1e-9 for the symmetric generalized PI and its analytic inverse."""
    n = len(w_rest) + 1
    span = float(env(U_HI) - env(U_LO))
    r = tuple(np.concatenate([[0.0], span * 0.4 * np.arange(1, n) / n]))
    p = H.GeneralizedPIParameters(env, env, r, tuple([w0] + w_rest), offset=offset)
    inv = H.InverseGeneralizedPI.from_forward(p, (U_LO, U_HI))
    u = reversal_path(points, 7)
    y = p.evaluate(u, p.virgin_state(u[0]))
    z0 = p.virgin_state(u[0])
    u_back = inv.predict(y, initial_state=z0)
    assert np.max(np.abs(u_back - u)) <= 1e-9 * max(1.0, np.max(np.abs(u)))
    y_back = p.evaluate(u_back, p.virgin_state(u[0]))
    assert np.max(np.abs(y_back - y)) <= 1e-9 * max(1.0, np.max(np.abs(y)))
    # the streaming compensator gives the same commands, one step at a time
    comp = inv.compensator()
    comp.reset(state=z0)
    np.testing.assert_array_equal([comp.step(float(t)) for t in y[:20]], u_back[:20])


def test_analytic_and_bracketing_inverse_agree_and_clamp(rng):
    g = tanh_env(2.0, 0.4, 0.1, 0.0)
    p = H.GeneralizedPIParameters(g, g, (0.0, 0.3, 0.8), (1.0, 0.5, 0.4))
    targets = 3.0 * np.sin(np.cumsum(rng.normal(0, 0.3, 500)))
    a = H.InverseGeneralizedPI.from_forward(p, (U_LO, U_HI)).compensator(initial_input=0.0)
    b = H.BracketingInverse.from_forward(p, (U_LO, U_HI)).compensator(initial_input=0.0)
    ua, ca = a.apply(targets, return_clamped=True)
    ub, cb = b.apply(targets, return_clamped=True)
    assert ca.any() and not ca.all()
    np.testing.assert_array_equal(ca, cb)
    assert np.max(np.abs(ua - ub)) < 1e-9
    assert ua.min() >= U_LO and ua.max() <= U_HI


def test_asymmetric_model_has_only_the_bracketing_inverse(rng):
    gl, gr = tanh_env(2.0, 0.4, 0.1, 0.0), tanh_env(1.6, 0.5, -0.1, 0.1)
    p = H.GeneralizedPIParameters(gl, gr, (0.0, 0.3, 0.8), (1.0, 0.5, 0.4))
    with pytest.raises(H.NotInvertibleError, match="no analytic inverse|symmetric"):
        H.InverseGeneralizedPI.from_forward(p, (U_LO, U_HI))
    u = reversal_path(list(rng.uniform(U_LO, U_HI, 15)), 10)
    y = p.evaluate(u, p.virgin_state(u[0]))
    u_back = H.BracketingInverse.from_forward(p, (U_LO, U_HI)).predict(y, initial_state=p.virgin_state(u[0]))
    assert np.max(np.abs(u_back - u)) < 1e-8
    with pytest.raises(H.NotInvertibleError, match="weights\\[0\\]"):
        H.GeneralizedPIParameters(gl, gr, (0.0, 0.3), (0.0, 1.0)).check_invertible()


def gpi_data(rng, asymmetric=False, n=6000):
    gl = tanh_env(1.2, 0.6, 0.3, 0.0)
    gr = tanh_env(1.0, 0.7, 0.1, 0.15) if asymmetric else gl
    truth = H.GeneralizedPIParameters(gl, gr, (0.0, 0.1, 0.25, 0.45), (1.0, 0.5, 0.3, 0.2), offset=0.2)
    t = np.linspace(0, 1, n)
    u = 2.5 * np.sin(2 * np.pi * 7 * t) * (1 - 0.7 * t) + 0.3 * np.sin(2 * np.pi * 41 * t)
    y = truth.evaluate(u, truth.virgin_state(u[0])) + rng.normal(0, 1e-4, u.size)
    return u, y


@pytest.mark.parametrize("asymmetric", [False, True], ids=["symmetric", "asymmetric"])
def test_fit_recovers_a_generalized_pi_and_enforces_monotonicity(rng, asymmetric):
    u, y = gpi_data(rng, asymmetric)
    est = H.GeneralizedPrandtlIshlinskii(n_operators=10, asymmetric=asymmetric).fit(u, y)
    assert est.fit_metrics_.rmse_percent_of_span < 0.3
    p = est.parameters_
    assert p.symmetric is (not asymmetric)
    assert p.weights[0] > 0 and min(p.weights[1:]) >= 0
    min_slope = 1e-3 * np.ptp(y) / np.ptp(u)
    assert p.min_next_step_slope(est.input_range_) >= min_slope * (1 - 1e-9)
    inv = est.inverse()
    assert isinstance(inv, H.BracketingInverse if asymmetric else H.InverseGeneralizedPI)
    u_back = inv.predict(est.predict(u))
    assert np.max(np.abs(u_back - u)) < 1e-8
    # better than the classical PI on a loop whose branches bend (the envelope)
    pi = H.PrandtlIshlinskii(n_operators=10).fit(u, y)
    assert est.fit_metrics_.rmse < 0.5 * pi.fit_metrics_.rmse


def test_fit_rejects_bad_hyperparameters():
    u = np.linspace(0, 1, 50)
    with pytest.raises(H.InvalidParameterError, match="envelope"):
        H.GeneralizedPrandtlIshlinskii(envelope="cubic").fit(u, u)
    with pytest.raises(H.InvalidParameterError, match="n_operators"):
        H.GeneralizedPrandtlIshlinskii(n_operators=0).fit(u, u)
    with pytest.raises(H.NotFittedError):
        H.GeneralizedPrandtlIshlinskii().predict(u)


@pytest.mark.parametrize("asymmetric", [False, True], ids=["analytic", "bracketing"])
def test_json_round_trip_gives_identical_outputs(tmp_path, rng, asymmetric):
    u, y = gpi_data(rng, asymmetric, n=3000)
    est = H.GeneralizedPrandtlIshlinskii(n_operators=8, asymmetric=asymmetric).fit(u, y)
    path = tmp_path / "gpi.json"
    saved = H.save_compensator(path, est, input_name="u_V", input_unit="V", output_name="y_um", output_unit="um")
    data = json.loads(path.read_text())
    assert data["schema_version"] == 2 and data["model"]["type"] == "generalized-prandtl-ishlinskii"
    assert data["inverse"]["type"] == ("bracketing" if asymmetric else "analytic")
    doc = H.load_compensator(path)
    assert doc.model == est.parameters_
    np.testing.assert_array_equal(doc.predict(u), est.predict(u))
    targets = est.predict(u)[:400]
    np.testing.assert_array_equal(doc.compensator().apply(targets), saved.compensator().apply(targets))
    # a version-1 document cannot hold the new model type
    data["schema_version"] = 1
    (tmp_path / "v1.json").write_text(json.dumps(data))
    with pytest.raises(H.CompensatorFormatError, match="needs schema_version >= 2"):
        H.load_compensator(tmp_path / "v1.json")


def test_analytic_inverse_edited_by_hand_is_rejected(tmp_path, rng):
    u, y = gpi_data(rng, n=2000)
    est = H.GeneralizedPrandtlIshlinskii(n_operators=6).fit(u, y)
    path = tmp_path / "gpi.json"
    H.save_compensator(path, est, input_name="u", input_unit="1", output_name="y", output_unit="1")
    data = json.loads(path.read_text())
    data["inverse"]["parameters"]["weights"][1] *= 1.1
    path.write_text(json.dumps(data))
    with pytest.raises(H.CompensatorFormatError, match="do not match the analytic inverse"):
        H.load_compensator(path)


@needs_cc
@pytest.mark.parametrize("asymmetric", [False, True], ids=["analytic", "bracketing"])
def test_c_export_matches_python(tmp_path, rng, asymmetric):
    from test_hysteresis_codegen import build, run_c

    gl = tanh_env(2.0, 0.4, 0.1, 0.0)
    gr = tanh_env(1.7, 0.45, -0.1, 0.1) if asymmetric else gl
    p = H.GeneralizedPIParameters(gl, gr, (0.0, 0.3, 0.7, 1.1), (0.9, 0.4, 0.25, 0.1), offset=0.2)
    inverse = H.BracketingInverse.from_forward(p, (U_LO, U_HI)) if asymmetric else H.InverseGeneralizedPI.from_forward(p, (U_LO, U_HI))
    exe = build(tmp_path, inverse)
    targets = 3.5 * np.sin(np.cumsum(rng.normal(0, 0.3, 3000)))
    py_u, py_clamped = inverse.compensator().apply(targets, return_clamped=True)
    c_u, c_clamped = run_c(exe, [("s", float(t)) for t in targets])
    assert np.max(np.abs(c_u - py_u)) <= 1e-12
    np.testing.assert_array_equal(c_clamped.astype(bool), py_clamped)
    assert py_clamped.any() and not py_clamped.all()
    u = np.clip(np.cumsum(rng.normal(0, 0.2, 2000)), U_LO, U_HI)
    c_y, _ = run_c(exe, [("r", float(u[0]))] + [("f", float(v)) for v in u])
    assert np.max(np.abs(c_y - p.evaluate(u, p.virgin_state(u[0])))) <= 1e-12
