"""KP-kernel discrete Preisach model: kernels, fit, exact inverse, export, and model choice on
an independent Preisach law (tests/preisach_law.py) with a non-uniform density and nested minor
loops."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from preisach_law import brute_force_relays, displacement_um, preisach_hysteresis

from dhcvt import hysteresis as H

U_LO, U_HI = 0.0, 100.0  # drive, V


def moves(points: list[float], n_per: int) -> np.ndarray:
    """Raised-cosine moves through the given reversal points (first point included once)."""
    out = [np.array([points[0]])]
    for a, b in zip(points[:-1], points[1:], strict=True):
        s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, n_per + 1)[1:])
        out.append(a + (b - a) * s)
    return np.concatenate(out)


def nested(lo: float, hi: float, depth: int) -> list[float]:
    """lo, hi, then ever smaller loops inside: nested minor loops."""
    pts, a, b = [lo, hi], lo, hi
    for _ in range(depth):
        w = b - a
        a, b = a + 0.25 * w, b - 0.2 * w
        pts += [a, b]
    return pts


@pytest.fixture(scope="module")
def law_data():
    """Drive (V) and measured displacement (um, with noise) of the law: decaying sweeps,
    nested minor loops and random reversals to fit on, then a held-out tail of new nested
    loops and reversals. Starts at the low end (all relays down, as the law starts)."""
    rng = np.random.default_rng(20261213)
    pts = [U_LO]
    for amp in np.linspace(50.0, 5.0, 14):
        pts += [50.0 + amp, 50.0 - amp]
    pts += nested(U_LO, U_HI, 5) + nested(U_LO + 10.0, U_HI, 4)[1:] + list(rng.uniform(U_LO, U_HI, 60))
    fit_part = moves(pts, 200)
    held = [float(fit_part[-1])] + nested(U_LO, U_HI, 6) + list(rng.uniform(U_LO, U_HI, 30)) + nested(U_LO + 20.0, U_HI - 5.0, 4)
    held_part = moves(held, 200)[1:]
    u = np.concatenate([fit_part, held_part])
    y_clean = displacement_um(u)
    y = y_clean + rng.normal(0.0, 2e-5 * np.ptp(y_clean), u.size)
    return u, y, held_part.size


def test_law_is_a_valid_preisach_test_case(law_data):
    """The law agrees with a brute-force relay grid (its own check), is representable by a
    rate-independent monotone model, and its loop is far from a PI loop (width varies)."""
    u, y, _ = law_data
    short = np.concatenate([np.linspace(0, 100, 40), np.linspace(100, 20, 40), np.linspace(20, 80, 30), np.linspace(80, 40, 20)])
    exact = preisach_hysteresis(short)
    grid = brute_force_relays(short, n=300)
    assert np.max(np.abs(grid - exact)) < 0.02 * np.ptp(exact)
    assert H.check_representable(u, y).errors == ()
    d = np.sign(np.diff(u, prepend=u[0]))

    def width(lo, hi):
        sel = (u > lo) & (u < hi) & (np.arange(u.size) > 400)
        return y[sel & (d < 0)].mean() - y[sel & (d > 0)].mean()

    assert width(55.0, 65.0) > 1.3 * width(15.0, 25.0)


def test_kernels_of_one_threshold_sum_to_a_classical_play():
    """Each KP kernel is the mass of the relays of one cell on a line r = const, so the kernels
    of one threshold add up to the classical play of that threshold (plus a constant), for any
    input path once the virgin states agree."""
    N = 10
    i, j = np.tril_indices(N)
    u = np.concatenate([np.linspace(50, 100, 51), np.linspace(100, 0, 101), np.linspace(0, 70, 71), np.linspace(70, 30, 41), np.linspace(30, 90, 61)])
    for k in (0, 1, 3):
        p = H.KPParameters(U_LO, U_HI, N, linear_weight=0.0, weights=tuple(np.where(i - j == k, 1.0, 0.0)))
        r = k * p.cell_width / 2
        pi = H.PIParameters((0.0, r) if r > 0 else (0.0,), (0.0, 1.0) if r > 0 else (1.0,))
        d = p.evaluate(u, p.virgin_state(u[0])) - pi.evaluate(u, pi.virgin_state(u[0]))
        np.testing.assert_allclose(d, d[0], atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(0.0, 100.0), min_size=3, max_size=25), st.integers(0, 2**31 - 1))
def test_wiping_out_property(points, seed):
    """A larger excursion erases the memory of the loops inside it (Preisach models:
    Mayergoyz 1991): after going beyond both extremes of an arbitrary history, the state is
    the one of that excursion alone."""
    rng = np.random.default_rng(seed)
    p = H.KPParameters(U_LO, U_HI, 8, linear_weight=0.01, weights=tuple(rng.uniform(0, 1, 36)))
    history = moves(points, 5)
    tail = np.array([105.0, -5.0, 60.0])  # beyond both ends, then a common path
    z1 = p.virgin_state(history[0])
    y1 = p.evaluate(np.concatenate([history, tail]), z1)[-3:]
    z2 = p.virgin_state(20.0)
    y2 = p.evaluate(tail, z2)
    np.testing.assert_allclose(y1, y2, atol=1e-12)


def test_fit_recovers_a_kp_model_and_keeps_the_density_non_negative(rng):
    u = moves([0.0, 100.0, 0.0] + list(rng.uniform(0, 100, 80)), 40)
    truth = H.KPParameters(U_LO, U_HI, 12, linear_weight=0.05, weights=tuple(rng.uniform(0.0, 0.05, 78) * (rng.uniform(size=78) > 0.4)))
    y = truth.evaluate(u, truth.virgin_state(u[0])) + rng.normal(0, 1e-5, u.size)
    est = H.KrasnoselskiiPokrovskii(n_levels=12).fit(u, y)
    assert est.fit_metrics_.rmse < 3e-5
    assert np.min(est.parameters_.weights) >= 0.0 and est.parameters_.linear_weight > 0
    assert est.density_.shape == (12, 12) and np.all(np.triu(est.density_, 1) == 0)
    u_back = est.inverse().predict(est.predict(u))
    assert np.max(np.abs(u_back - u)) < 1e-8


def test_min_slope_is_enforced_where_the_data_are_flat(rng):
    """A saturating output (flat top) would make a free fit non-invertible; the bound keeps
    the next-step slope >= min_slope."""
    u = moves([0.0, 100.0] + list(rng.uniform(0, 100, 30)), 50)
    y = np.tanh((u - 30.0) / 10.0)  # flat above ~60 V
    est = H.KrasnoselskiiPokrovskii(n_levels=10, min_slope=1e-3, check="ignore").fit(u, y)
    assert est.parameters_.min_next_step_slope() >= 1e-3 * (1 - 1e-12)
    est.parameters_.check_invertible()


def test_bad_parameters_are_named():
    with pytest.raises(H.InvalidParameterError, match="weights: expected N\\(N\\+1\\)/2 = 6"):
        H.KPParameters(0.0, 1.0, 3, linear_weight=1.0, weights=(1.0, 2.0))
    with pytest.raises(H.NotInvertibleError, match="weights\\[1\\]"):
        H.KPParameters(0.0, 1.0, 2, linear_weight=1.0, weights=(1.0, -1.0, 0.0)).check_invertible()
    with pytest.raises(H.InvalidParameterError, match="n_levels"):
        H.KrasnoselskiiPokrovskii(n_levels=0).fit(np.linspace(0, 1, 20), np.linspace(0, 1, 20))


CC = shutil.which("cc") or shutil.which("gcc")


@pytest.mark.skipif(CC is None, reason="no C compiler on this machine")
def test_c_export_matches_python(tmp_path, rng):
    from test_hysteresis_codegen import build, run_c

    p = H.KPParameters(U_LO, U_HI, 8, linear_weight=0.02, weights=tuple(rng.uniform(0, 0.05, 36)))
    inverse = H.BracketingInverse.from_forward(p, (U_LO, U_HI))
    exe = build(tmp_path, inverse)
    targets = p.evaluate(np.array([0.0, 100.0]), p.virgin_state(0.0))
    t = np.mean(targets) + 0.7 * np.ptp(targets) * np.sin(np.cumsum(rng.normal(0, 0.2, 2000)))
    py_u, py_clamped = inverse.compensator().apply(t, return_clamped=True)
    c_u, c_clamped = run_c(exe, [("s", float(v)) for v in t])
    assert np.max(np.abs(c_u - py_u)) <= 1e-12
    np.testing.assert_array_equal(c_clamped.astype(bool), py_clamped)
    uu = np.clip(np.cumsum(rng.normal(0, 3, 1500)) + 50, U_LO, U_HI)
    c_y, _ = run_c(exe, [("r", float(uu[0]))] + [("f", float(v)) for v in uu])
    assert np.max(np.abs(c_y - p.evaluate(uu, p.virgin_state(uu[0])))) <= 1e-12


@pytest.mark.slow
def test_model_choice_and_compensation_on_an_independent_preisach_law(law_data, tmp_path):
    """Acceptance: with every family as a candidate, the chosen model's held-out max error is
    <= 0.1 % of the output span where the classical PI's is >= 0.3 %; the compensator loaded
    back from the saved JSON cuts the law's max tracking error >= 10x against the best
    affine (hysteresis-free) inverse command."""
    u, y, n_hold = law_data
    sel = H.select_model(u, y, n_holdout=n_hold)
    chosen = sel.results[sel.chosen]
    print("\n" + sel.table() + "\n" + sel.reason)
    kinds = {r.candidate.kind for r in sel.results}
    assert kinds == {"pi", "modified-pi", "generalized-pi", "preisach"}
    assert chosen.holdout_max_abs_error_percent_of_span <= 0.1
    pi_max = min(r.holdout_max_abs_error_percent_of_span for r in sel.results if r.candidate.kind == "pi")
    assert pi_max >= 0.3
    # both scores are in the document's selection record and on each result
    assert all(np.isfinite([r.holdout_rmse, r.holdout_max_abs_error]).all() for r in sel.results)

    path = tmp_path / "comp.json"
    H.save_compensator(path, sel.model, input_name="drive_V", input_unit="V", output_name="displacement_um", output_unit="um",
                       provenance={"sources": [], "selection": [r.to_dict() for r in sel.results]})
    doc = H.load_compensator(path)
    saved = json.loads(path.read_text())
    assert saved["provenance"]["selection"][sel.chosen]["holdout_max_abs_error"] == chosen.holdout_max_abs_error

    # targets: smooth reversals inside the reachable output range, a path not used to fit
    rng = np.random.default_rng(7)
    y_lo, y_hi = float(displacement_um(np.array([U_LO]))[0]), float(displacement_um(np.array([U_LO, U_HI]))[1])
    pts = [y_lo + 0.02 * (y_hi - y_lo)] + list(rng.uniform(y_lo + 0.05 * (y_hi - y_lo), y_hi - 0.05 * (y_hi - y_lo), 40))
    targets = moves(pts, 150)
    comp = doc.compensator(initial_input=U_LO)  # the law starts with every relay down, at the low end
    u_comp = comp.apply(targets)
    err_comp = np.max(np.abs(displacement_um(np.concatenate([[U_LO], u_comp]))[1:] - targets))
    n_fit = u.size - n_hold
    A = np.column_stack([np.ones(n_fit), y[:n_fit]])
    a, b = np.linalg.lstsq(A, u[:n_fit], rcond=None)[0]
    u_affine = np.clip(a + b * targets, U_LO, U_HI)
    err_affine = np.max(np.abs(displacement_um(np.concatenate([[U_LO], u_affine]))[1:] - targets))
    print(f"max tracking error: compensated {err_comp:.4g} um, affine {err_affine:.4g} um, factor {err_affine / err_comp:.1f}")
    assert err_affine >= 10.0 * err_comp
