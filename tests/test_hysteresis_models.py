"""Play operator and classical PI: worked example, defining properties, fit recovery."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dhcvt import hysteresis as H
from dhcvt.hysteresis.parameters import PIParameters

# Worked example (STYLE.md, "Reference values"; inverse formulas after Kuhnen 2003):
# thresholds (0, 1), weights (1, 1), input 0 -> 3 -> 0 in steps of 1.
WORKED_U = [0.0, 1.0, 2.0, 3.0, 2.0, 1.0, 0.0]
WORKED_Y = [0.0, 1.0, 3.0, 5.0, 4.0, 3.0, 1.0]
WORKED = PIParameters(thresholds=(0.0, 1.0), weights=(1.0, 1.0))


def run(params, u, state=None):
    u = np.asarray(u, dtype=float)
    z = params.virgin_state(u[0]) if state is None else np.array(state, dtype=float)
    return params.evaluate(u, z), z


def test_worked_example_forward():
    y, _ = run(WORKED, WORKED_U, state=[0.0, 0.0])
    assert y.tolist() == WORKED_Y


def test_worked_example_inverse_weights_and_exact_input():
    inv = WORKED.inverse_parameters()
    assert inv.weights == (1.0, -0.5)
    assert inv.thresholds == (0.0, 1.0)  # r'_1 = w_0 (r_1 - r_0) = 1
    u_back = H.InversePrandtlIshlinskii.from_forward(WORKED, (-10.0, 10.0)).predict(WORKED_Y, initial_state=[0.0, 0.0])
    assert u_back.tolist() == WORKED_U


def test_play_operator_explicit_state_continues_a_signal():
    u = np.linspace(0.0, 4.0, 9).tolist() + np.linspace(4.0, -2.0, 13).tolist()
    r = [0.0, 0.5, 1.5]
    whole, final = H.play_operator(u, r)
    first, mid = H.play_operator(u[:10], r)
    second, final2 = H.play_operator(u[10:], r, initial_state=mid)
    np.testing.assert_array_equal(np.vstack([first, second]), whole)
    np.testing.assert_array_equal(final, final2)


def test_play_operator_rejects_negative_threshold():
    with pytest.raises(H.InvalidParameterError, match="thresholds"):
        H.play_operator([0.0, 1.0], [0.0, -1.0])


# ----- property tests -------------------------------------------------------------------------

pi_params = st.integers(min_value=1, max_value=6).flatmap(
    lambda n: st.tuples(
        st.lists(st.floats(0.05, 2.0), min_size=n - 1, max_size=n - 1),
        st.lists(st.floats(0.01, 3.0), min_size=n, max_size=n),
        st.floats(-5.0, 5.0),
    )
)
signals = st.lists(st.floats(-10.0, 10.0), min_size=2, max_size=40)


def make_pi(spec):
    gaps, weights, offset = spec
    thresholds = np.concatenate([[0.0], np.cumsum(gaps)])
    return PIParameters(thresholds=tuple(thresholds), weights=tuple(weights), offset=offset)


@settings(max_examples=60, deadline=None)
@given(pi_params, signals, st.integers(1, 5))
def test_rate_independence(spec, u, n_insert):
    """Inserting monotone intermediate samples changes nothing at the original samples."""
    p = make_pi(spec)
    y, _ = run(p, u)
    dense, idx = [u[0]], [0]
    for a, b in zip(u[:-1], u[1:], strict=True):
        dense.extend(np.linspace(a, b, n_insert + 2)[1:].tolist())
        idx.append(len(dense) - 1)
    y_dense, _ = run(p, dense)
    np.testing.assert_allclose(y_dense[idx], y, rtol=0, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(pi_params, signals)
def test_lipschitz_bound(spec, u):
    """|Δy| <= sum_i |w_i| |Δu| (each play is 1-Lipschitz in the sup norm)."""
    p = make_pi(spec)
    y, _ = run(p, u)
    bound = np.sum(np.abs(p.weights)) * np.abs(np.diff(u))
    assert np.all(np.abs(np.diff(y)) <= bound + 1e-9)


@settings(max_examples=60, deadline=None)
@given(pi_params, signals)
def test_monotone_branches_for_nonnegative_weights(spec, u):
    """With w_i >= 0 the output moves with the input: sign(Δy) ∈ {0, sign(Δu)}."""
    p = make_pi(spec)
    y, _ = run(p, u)
    du, dy = np.diff(u), np.diff(y)
    assert np.all(dy * du >= -1e-12)
    # and at least the linear part w_0 moves it
    assert np.all(np.abs(dy) >= p.weights[0] * np.abs(du) - 1e-9)


@settings(max_examples=60, deadline=None)
@given(pi_params, st.floats(-3.0, 3.0), st.floats(0.5, 6.0), st.floats(0.05, 0.45), signals)
def test_wiping_out_of_inner_loops(spec, centre, amplitude, inner_frac, history):
    """An excursion beyond an earlier inner loop erases it (Mayergoyz 1991, wiping-out).

    Two histories that differ only by an inner loop inside [centre - a, centre + a] give the
    same output once the input has gone to centre + a and then to centre - a (the maximum is
    wiped out by centre + a, the minimum by centre - a).
    """
    p = make_pi(spec)
    hi, lo = centre + amplitude, centre - amplitude
    inner = [centre + inner_frac * amplitude, centre - inner_frac * amplitude, centre]
    base = list(history) + [centre]
    tail = [hi, lo]
    y1, _ = run(p, base + tail)
    y2, _ = run(p, base + inner + tail)
    assert y1[-1] == pytest.approx(y2[-1], abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(pi_params, signals)
def test_inverse_of_forward_is_identity(spec, u):
    p = make_pi(spec)
    y, _ = run(p, u)
    inv = H.InversePrandtlIshlinskii.from_forward(p, (-20.0, 20.0))
    u_back = inv.predict(y, initial_state=p.virgin_state(u[0]))
    np.testing.assert_allclose(u_back, u, rtol=0, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(pi_params, signals)
def test_bracketing_inverse_agrees_with_analytic(spec, u):
    p = make_pi(spec)
    y, _ = run(p, u)
    z0 = p.virgin_state(u[0])
    analytic = H.InversePrandtlIshlinskii.from_forward(p, (-20.0, 20.0)).predict(y, initial_state=z0)
    bracketing = H.BracketingInverse.from_forward(p, (-20.0, 20.0))
    numeric = bracketing.predict(y, initial_state=z0)
    # The bracketing stops within its output tolerance; with non-negative weights every branch
    # rises at least with the first weight w_0, so the input is then within tolerance / w_0.
    input_tolerance = bracketing.tolerance / min(p.weights[0], sum(p.weights))
    np.testing.assert_allclose(numeric, analytic, rtol=0, atol=max(1e-9, 1.01 * input_tolerance))


def test_not_invertible_names_the_weight_sum():
    p = PIParameters(thresholds=(0.0, 1.0, 2.0), weights=(1.0, -0.5, -0.7))
    with pytest.raises(H.NotInvertibleError, match="W_2"):
        p.inverse_parameters()


def test_parameters_validate_and_round_trip():
    with pytest.raises(H.InvalidParameterError, match="r_0 = 0"):
        PIParameters(thresholds=(0.5, 1.0), weights=(1.0, 1.0))
    with pytest.raises(H.InvalidParameterError, match="strictly increasing"):
        PIParameters(thresholds=(0.0, 1.0, 1.0), weights=(1.0, 1.0, 1.0))
    with pytest.raises(H.InvalidParameterError, match="finite"):
        PIParameters(thresholds=(0.0, 1.0), weights=(1.0, float("nan")))
    p = PIParameters(thresholds=(0.0, 0.25, 1.0 / 3.0), weights=(0.7, 0.1, 0.2), offset=-0.125)
    assert PIParameters.from_dict(p.to_dict()) == p
    with pytest.raises(TypeError):
        PIParameters.from_dict({**p.to_dict(), "extra": 1})


# ----- estimator --------------------------------------------------------------------------------


def excitation(n: int) -> np.ndarray:
    """Decaying sine with a faster ripple: major and minor loops over [-3, 3]."""
    t = np.linspace(0.0, 1.0, n)
    return 2.6 * (1.0 - 0.7 * t) * np.sin(2 * np.pi * 5 * t) + 0.4 * np.sin(2 * np.pi * 31 * t)


def test_fit_recovers_known_pi_parameters_from_noisy_data(rng):
    """Stage 2 of the reference test: data from known parameters, noise std 1e-3 (0.1 % of
    the output span ≈ 10): weights recovered within 0.02 absolute, offset within 0.01."""
    truth = PIParameters(thresholds=(0.0, 0.3, 0.6, 0.9, 1.2), weights=(0.8, 0.5, 0.3, 0.2, 0.1), offset=0.25)
    u = excitation(20000)
    y_clean, _ = run(truth, u)
    y = y_clean + rng.normal(0.0, 1e-3, u.size)
    model = H.PrandtlIshlinskii(n_operators=5, thresholds=list(truth.thresholds[1:])).fit(u, y)
    np.testing.assert_allclose(model.weights_, truth.weights, atol=0.02)
    assert model.offset_ == pytest.approx(truth.offset, abs=0.01)
    assert model.fit_metrics_.rmse == pytest.approx(1e-3, rel=0.1)  # down to the noise
    assert model.score(u, y) > 0.9999


def test_fit_weights_are_nonnegative_and_p0_positive(rng):
    u = excitation(5000)
    y = np.tanh(u) + rng.normal(0, 1e-3, u.size)
    model = H.PrandtlIshlinskii(n_operators=12, thresholds="quantile").fit(u, y)
    assert np.all(model.weights_ >= 0)
    assert model.weights_[0] > 0
    assert np.all(np.diff(model.thresholds_) > 0)


def test_reversal_thresholds_are_dense_where_the_loops_reverse_and_ignore_the_jump_between_records():
    """thresholds='reversals': quantiles of half the travel since the last reversal. A major
    loop of half-span 1 with six minor loops of half-span 0.1 puts most thresholds below 0.1,
    where the uniform rule puts one; the jump from one record to the next is no travel."""
    major = np.concatenate([np.linspace(0.0, 1.0, 51), np.linspace(1.0, -1.0, 101)[1:], np.linspace(-1.0, 0.5, 76)[1:]])
    minor = np.tile(np.concatenate([np.linspace(0.5, 0.3, 11)[1:], np.linspace(0.3, 0.5, 11)[1:]]), 6)
    u = np.concatenate([major, minor])
    y = u + 0.1 * np.tanh(u)
    rev = H.PrandtlIshlinskii(n_operators=9, thresholds="reversals", check="ignore").fit(u, y)
    uni = H.PrandtlIshlinskii(n_operators=9, check="ignore").fit(u, y)
    assert np.count_nonzero(rev.thresholds_[1:] < 0.1) >= 3 > np.count_nonzero(uni.thresholds_[1:] < 0.1)
    assert np.all(np.diff(rev.thresholds_) > 0) and rev.thresholds_[-1] <= 1.0
    # a second record far away: fitted as its own record it moves no threshold past the loops
    far = 5.0 + major
    both = np.concatenate([u, far])
    split = H.ModifiedPrandtlIshlinskii(n_operators=6, n_knots=1, thresholds="reversals", check="ignore")
    split.fit(both, both, record_starts=[u.size])
    joined = H.ModifiedPrandtlIshlinskii(n_operators=6, n_knots=1, thresholds="reversals", check="ignore")
    joined.fit(both, both)
    assert split.parameters_.thresholds[-1] <= 1.0 < joined.parameters_.thresholds[-1]
    with pytest.raises(H.InvalidParameterError, match="'reversals'"):
        H.PrandtlIshlinskii(n_operators=4, thresholds="amplitude").fit(u, y)


def test_predict_before_fit_raises_not_fitted():
    with pytest.raises(H.NotFittedError, match="not fitted"):
        H.PrandtlIshlinskii().predict([0.0, 1.0])
    with pytest.raises(AttributeError):
        H.ModifiedPrandtlIshlinskii().parameters_  # noqa: B018


def test_hyperparameters_stored_as_given_and_validated_in_fit():
    est = H.PrandtlIshlinskii(n_operators=-3)
    assert est.get_params()["n_operators"] == -3
    with pytest.raises(H.InvalidParameterError, match="n_operators"):
        est.fit(excitation(100), excitation(100))
    with pytest.raises(TypeError):
        H.PrandtlIshlinskii(n_operator=3)  # unknown keyword


def test_initial_state_from_recorded_history():
    truth = PIParameters(thresholds=(0.0, 0.5, 1.0), weights=(1.0, 0.5, 0.25))
    u = excitation(400)
    y, _ = run(truth, u)
    model = H.PrandtlIshlinskii(n_operators=3, thresholds=[0.5, 1.0]).fit(u, y)
    warm = model.state_after(u[:200])
    np.testing.assert_allclose(model.predict(u[200:], initial_state=warm), y[200:], atol=1e-9)


def test_record_starts_restart_virgin_state():
    """Two records concatenated: with record_starts the second is fitted and predicted from a
    virgin state, as it was generated; without, the jump between records is a fake input move."""
    truth = PIParameters(thresholds=(0.0, 0.5, 1.0), weights=(1.0, 0.5, 0.25))
    u1, u2 = excitation(400), excitation(300)[::-1] + 0.5
    y = np.concatenate([run(truth, u1)[0], run(truth, u2)[0]])
    u = np.concatenate([u1, u2])
    model = H.PrandtlIshlinskii(n_operators=3, thresholds=[0.5, 1.0]).fit(u, y, record_starts=[400])
    np.testing.assert_allclose(model.weights_, truth.weights, atol=1e-9)
    np.testing.assert_allclose(model.predict(u, record_starts=[400]), y, atol=1e-9)
    assert np.max(np.abs(model.predict(u) - y)) > 1e-3  # continuing the state is wrong here
    with pytest.raises(H.InvalidParameterError, match="record_starts"):
        model.predict(u, record_starts=[10_000])


def test_inverse_state_runs_the_inverse_pi_as_a_plain_pi_model():
    """The inverse parameters are a PI model of the output; started from inverse_state(z) it
    continues the analytic compensator exactly (Brokate & Sprekels 1996, sec. 2.5)."""
    p = PIParameters(thresholds=(0.0, 0.4, 0.9), weights=(0.8, 0.3, 0.2), offset=0.1)
    u = excitation(500)
    y, _ = run(p, u)
    z_mid = p.virgin_state(u[0])
    p.evaluate(u[:250], z_mid)
    inv = p.inverse_parameters()
    u_back = inv.evaluate(y[250:], p.inverse_state(z_mid))
    np.testing.assert_allclose(u_back, u[250:], atol=1e-9)
