"""Asymmetric (modified) PI: monotone next-step map by construction, exact inverse, and
compensation of a hysteresis that is not a PI model (Bouc-Wen with varying loop width)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from dhcvt import hysteresis as H
from dhcvt.hysteresis import play as _k
from dhcvt.hysteresis.parameters import ModifiedPIParameters

# Rig scale (DESIGN §3): motor angle -120..55 rad -> sphere angle ≈ motor / 201.6,
# loop half-width ≈ 0.03 rad, wider at one end, asymmetric up/down.
U_LO, U_HI = -120.0, 55.0


@njit(cache=True)
def bouc_wen_rig(u, n_sub):
    """Rate-independent Bouc-Wen loop (normalised form as reviewed by Ismail, Ikhouane & Rodellar 2009,
    n = 2, beta/gamma split 0.6/0.4 for the up/down asymmetry), with a width that grows with
    the input (tanh profile: 0.015..0.045 rad) and a quadratic backbone. Parameters chosen so
    the output never moves against the input (min slope ≈ 5e-4 rad/rad): a physical rig."""
    y = np.empty(u.size)
    z = 0.0
    for k in range(u.size):
        du = (u[k] - u[k - 1]) / n_sub if k > 0 else 0.0
        for _ in range(n_sub):
            s = 1.0 if du >= 0 else -1.0
            sz = 1.0 if z >= 0 else -1.0
            z += 0.08 * du * (1.0 - (0.6 * s * sz + 0.4) * abs(z) ** 2)
        uk = u[k]
        c = 0.03 * (1.0 + 0.5 * np.tanh((uk + 30.0) / 40.0))
        y[k] = uk / 201.6 + 1e-6 * (uk + 120.0) ** 2 - c * z
    return y


def sweep(n):
    t = np.linspace(0.0, 1.0, n)
    u = -32.5 + 87.5 * (1 - 0.8 * t) * np.sin(2 * np.pi * 6 * t) + 8 * np.sin(2 * np.pi * 37 * t)
    return np.clip(u, U_LO, U_HI)


def reversals(n, n_rev, rng):
    """Smooth (raised-cosine) moves between random reversal points: minor loops of all sizes."""
    pts = rng.uniform(U_LO, U_HI, n_rev)
    pts[0] = 0.5 * (U_LO + U_HI)
    seg = n // (n_rev - 1)
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, seg, endpoint=False))
    return np.concatenate([a + (b - a) * s for a, b in zip(pts[:-1], pts[1:], strict=True)])


@pytest.fixture
def rig_data(rng):
    u = np.concatenate([sweep(20000), reversals(40000, 120, rng)])
    y = bouc_wen_rig(u, 4) + rng.normal(0.0, 2e-4, u.size)
    return u, y


def test_bouc_wen_plant_is_a_valid_test_case(rig_data):
    """The plant is monotone (representable) and its loop is wider at the high end."""
    u, y = rig_data
    assert H.check_representable(u, y).errors == ()
    clean = bouc_wen_rig(u, 4)
    d = np.sign(np.diff(u, prepend=u[0]))

    def width(lo, hi):
        sel = (u > lo) & (u < hi)
        return clean[sel & (d < 0)].mean() - clean[sel & (d > 0)].mean()

    assert width(20.0, 40.0) > 1.5 * width(-100.0, -80.0)


def test_compensates_non_pi_hysteresis_10x_rms_5x_max(rig_data, rng):
    """Acceptance: on a trajectory not used for fitting, the compensator cuts the
    tracking error against the best affine (hysteresis-free) inverse by >= 10x RMS, >= 5x max."""
    u, y = rig_data
    model = H.ModifiedPrandtlIshlinskii(n_operators=8, n_knots=5, n_segments=8, max_threshold=40.0).fit(u, y)
    t = np.linspace(0.0, 1.0, 20000)
    target = np.interp(t, np.linspace(0, 1, 30), rng.uniform(-0.45, 0.25, 30))
    target = np.convolve(target, np.ones(200) / 200, mode="same")[300:-300]
    a, b = np.polyfit(u, y, 1)
    naive = (target - b) / a
    err_naive = bouc_wen_rig(naive, 4) - target
    # compensator and plant both start virgin at rest at the naive first command
    comp = model.compensator(valid_input_range=(U_LO, U_HI), initial_input=float(naive[0]))
    commands = comp.apply(target)
    err_comp = bouc_wen_rig(np.concatenate([[naive[0]], commands]), 4)[1:] - target
    rms_ratio = np.sqrt(np.mean(err_naive**2)) / np.sqrt(np.mean(err_comp**2))
    max_ratio = np.max(np.abs(err_naive)) / np.max(np.abs(err_comp))
    assert rms_ratio >= 10.0, rms_ratio
    assert max_ratio >= 5.0, max_ratio


def test_modified_pi_beats_classical_on_varying_width(rig_data):
    u, y = rig_data
    classical = H.PrandtlIshlinskii(n_operators=16, max_threshold=60.0).fit(u, y)
    modified = H.ModifiedPrandtlIshlinskii(n_operators=8, n_knots=5, max_threshold=40.0).fit(u, y)
    assert modified.fit_metrics_.rmse < 0.5 * classical.fit_metrics_.rmse


def test_fitted_model_is_invertible_and_inverse_returns_input(rig_data):
    u, y = rig_data
    model = H.ModifiedPrandtlIshlinskii(n_operators=8, n_knots=5, max_threshold=40.0).fit(u, y)
    p = model.parameters_
    p.check_invertible()
    assert p.min_next_step_slope() >= 0.999 * 1e-3 * np.ptp(y) / np.ptp(u)  # the default min_slope
    y_model = model.predict(u[:3000])
    inv = model.inverse()
    u_back = inv.predict(y_model, initial_state=p.virgin_state(u[0]))
    np.testing.assert_allclose(model.predict(u_back), y_model, rtol=0, atol=10 * inv.tolerance)


# ----- monotone next-step map, by construction ----------------------------------------------------


def random_mpi(draw_w, slope_margin):
    """An MPI whose slopes are set just above the bound m(u) > 0 (tight construction)."""
    K, n = draw_w.shape
    base = ModifiedPIParameters(
        slope_breakpoints=(-1.0, 0.0, 1.0),
        slopes=(1.0, 1.0, 1.0, 1.0),
        density_knots=tuple(np.linspace(-1.5, 1.5, K)),
        thresholds=tuple(np.linspace(0.1, 1.2, n)),
        weights=tuple(tuple(row) for row in draw_w),
    )
    lefts, m_l, m_r = base.slope_bound_profile()
    # raise each slope so that m(u) >= slope_margin on its segment
    need = np.zeros(4)
    b = np.array(base.slope_breakpoints)
    for a, ml, mr in zip(lefts, m_l, m_r, strict=True):
        j = int(np.searchsorted(b, a + 1e-9 if np.isfinite(a) else -1e9))
        need[j] = max(need[j], 1.0 - min(ml, mr) + slope_margin)
    return ModifiedPIParameters(
        slope_breakpoints=base.slope_breakpoints,
        slopes=tuple(need),
        density_knots=base.density_knots,
        thresholds=base.thresholds,
        weights=base.weights,
    )


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 4).flatmap(lambda K: st.lists(st.lists(st.floats(0.0, 2.0), min_size=3, max_size=3), min_size=K, max_size=K)),
    st.lists(st.floats(-2.5, 2.5), min_size=2, max_size=25),
    st.floats(1e-3, 0.1),
)
def test_next_step_map_strictly_increasing_when_bound_positive(weights, history, margin):
    """For any state reached by any history, f(u) = model(u | state) increases with slope
    >= min_next_step_slope() on a fine grid (finite differences)."""
    p = random_mpi(np.array(weights), margin)
    p.check_invertible()
    z = p.virgin_state(history[0])
    p.evaluate(np.array(history), z)
    grid = np.linspace(-3.0, 3.0, 2001)
    P = p.channels()
    f = np.array([_k._next_output(g, P, p.offset, z) for g in grid])
    slopes = np.diff(f) / np.diff(grid)
    assert np.all(slopes >= p.min_next_step_slope() - 1e-9)
    assert np.all(slopes > 0)


def test_check_invertible_rejects_non_monotone_parameters():
    p = ModifiedPIParameters(
        slope_breakpoints=(),
        slopes=(0.1,),
        density_knots=(0.0,),
        thresholds=(0.5,),
        weights=((1.0,),),
    )
    # m(u) = 0.1 - 1.0 < 0: right after a reversal the output would run against the input
    with pytest.raises(H.NotInvertibleError, match="m\\(u\\)"):
        p.check_invertible()
    z = p.virgin_state(0.0)
    p.evaluate(np.array([0.0, 2.0]), z)
    P = p.channels()
    f = [_k._next_output(g, P, p.offset, z) for g in (2.0, 1.9)]
    assert f[1] > f[0]  # the map really decreases: the check is not overcautious here
    negative = ModifiedPIParameters(slope_breakpoints=(), slopes=(1.0,), density_knots=(0.0,), thresholds=(0.5,), weights=((-0.1,),))
    with pytest.raises(H.NotInvertibleError, match="weights\\[0\\]\\[0\\]"):
        negative.check_invertible()


def test_fit_keeps_monotone_even_when_data_push_against_it(rng):
    """Data whose branches go almost flat after each reversal: y = 0.02 u - 0.0199 E_0.4[u]
    (stop operator), so the true next-step slope right after a reversal is 1e-4. Asked for
    min_slope = 1e-3, the fit must give up accuracy rather than that bound: the constraint is
    active (the fitted bound sits at 1e-3, not above it)."""
    u = sweep(6000) / 40.0
    z, _ = H.play_operator(u, [0.4])
    stop = u - z[:, 0]
    y = 0.02 * u - 0.0199 * stop + rng.normal(0, 1e-5, u.size)
    model = H.ModifiedPrandtlIshlinskii(n_operators=4, n_knots=3, min_slope=1e-3).fit(u, y)
    bound = model.parameters_.min_next_step_slope()
    assert bound >= 1e-3 * (1 - 1e-6)
    assert bound <= 1.5e-3
    model.parameters_.check_invertible()


def test_parameters_round_trip_and_validation():
    p = ModifiedPIParameters(
        slope_breakpoints=(0.0,), slopes=(1.0, 2.0), density_knots=(-1.0, 1.0), thresholds=(0.25, 0.5), weights=((0.1, 0.2), (0.3, 0.4)), offset=1.5
    )
    assert ModifiedPIParameters.from_dict(p.to_dict()) == p
    with pytest.raises(H.InvalidParameterError, match="weights\\[1\\]"):
        ModifiedPIParameters(slope_breakpoints=(0.0,), slopes=(1.0, 2.0), density_knots=(-1.0, 1.0), thresholds=(0.25, 0.5), weights=((0.1, 0.2), (0.3,)))
    with pytest.raises(H.InvalidParameterError, match="slopes"):
        ModifiedPIParameters(slope_breakpoints=(0.0,), slopes=(1.0,), density_knots=(0.0,), thresholds=(0.25,), weights=((0.1,),))


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 4).flatmap(lambda K: st.lists(st.lists(st.floats(0.0, 2.0), min_size=3, max_size=3), min_size=K, max_size=K)),
    st.lists(st.floats(-2.5, 2.5), min_size=2, max_size=40),
    st.floats(1e-2, 0.5),
)
def test_bracketing_inverse_of_forward_is_identity(weights, u, margin):
    """inverse ∘ forward = identity for the modified PI: the solver's output tolerance over
    the smallest next-step slope bounds the input error."""
    p = random_mpi(np.array(weights), margin)
    u = np.asarray(u)
    y = p.evaluate(u, p.virgin_state(u[0]))
    inv = H.BracketingInverse.from_forward(p, (-3.0, 3.0))
    u_back = inv.predict(y, initial_state=p.virgin_state(u[0]))
    np.testing.assert_allclose(u_back, u, rtol=0, atol=2 * inv.tolerance / p.min_next_step_slope() + 1e-12)
