"""Streaming compensator, representability checks and model choice."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dhcvt import hysteresis as H
from dhcvt.hysteresis.parameters import PIParameters

PI = PIParameters(thresholds=(0.0, 0.4, 0.8), weights=(1.0, 0.5, 0.25), offset=0.3)


def excitation(n: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)
    return 2.5 * (1.0 - 0.6 * t) * np.sin(2 * np.pi * 5 * t) + 0.3 * np.sin(2 * np.pi * 29 * t)


@pytest.mark.parametrize("kind", ["analytic", "bracketing"])
def test_forward_of_compensator_gives_target_back(kind, rng):
    """Forward ∘ inverse = identity: 1e-9 for the analytic inverse, the stated
    tolerance for the bracketing one."""
    cls = H.InversePrandtlIshlinskii if kind == "analytic" else H.BracketingInverse
    inv = cls.from_forward(PI, (-5.0, 5.0))
    comp = inv.compensator(initial_input=0.0)
    targets = PI.evaluate(excitation(3000), PI.virgin_state(0.0))  # reachable by construction
    commands = np.array([comp.step(float(t)) for t in targets])
    assert not comp.clamped
    achieved = PI.evaluate(commands, PI.virgin_state(0.0))
    tol = 1e-9 if kind == "analytic" else 10 * inv.tolerance
    assert np.max(np.abs(achieved - targets)) <= tol


def test_step_and_apply_agree_and_reset_restarts(rng):
    comp = H.InversePrandtlIshlinskii.from_forward(PI, (-5.0, 5.0)).compensator(initial_input=0.0)
    targets = rng.uniform(-2.0, 2.0, 200)
    stepped = np.array([comp.step(float(t)) for t in targets])
    state_after = comp.state
    comp.reset()
    applied = comp.apply(targets)
    np.testing.assert_array_equal(stepped, applied)
    np.testing.assert_array_equal(comp.state, state_after)
    comp.reset(state=state_after)
    np.testing.assert_array_equal(comp.state, state_after)
    with pytest.raises(TypeError):
        comp.reset(1.0, state=state_after)


def test_clamp_flag_and_range():
    inv = H.InversePrandtlIshlinskii.from_forward(PI, (-1.0, 1.0))
    comp = inv.compensator(initial_input=0.0)
    # the output at u = 1 from rest at 0 is 0.3 + 1*1 + 0.5*0.6 + 0.25*0.2 = 1.65
    assert comp.step(1.6) < 1.0 and not comp.clamped
    assert comp.step(50.0) == 1.0 and comp.clamped
    assert comp.step(-50.0) == -1.0 and comp.clamped
    assert -1.0 < comp.step(0.3) < 1.0 and not comp.clamped


def test_clamped_state_follows_the_clamped_command():
    """After a clamp the compensator's plant model saw the clamped command, so feeding the
    commands to the forward model reproduces the reachable targets afterwards."""
    for cls in (H.InversePrandtlIshlinskii, H.BracketingInverse):
        comp = cls.from_forward(PI, (-1.0, 1.0)).compensator(initial_input=0.0)
        targets = np.array([0.5, 5.0, 1.0, 0.2, -0.5])
        commands = comp.apply(targets)
        achieved = PI.evaluate(commands, PI.virgin_state(0.0))
        np.testing.assert_allclose(achieved[[0, 2, 3, 4]], targets[[0, 2, 3, 4]], atol=1e-9)


def test_explicit_state_step_is_pure():
    inv = H.InversePrandtlIshlinskii.from_forward(PI, (-5.0, 5.0))
    z = PI.virgin_state(0.0)
    u1, z1, clamped = inv.step(1.0, z)
    np.testing.assert_array_equal(z, PI.virgin_state(0.0))  # input state untouched
    u2, _, _ = inv.step(1.0, z)
    assert u1 == u2 and not clamped
    assert PI.evaluate(np.array([u1]), z.copy())[0] == pytest.approx(1.0, abs=1e-12)


# ----- representability ------------------------------------------------------------------------


def test_clean_pi_data_pass_the_checks(rng):
    u = excitation(5000)
    y = PI.evaluate(u, PI.virgin_state(u[0])) + rng.normal(0, 1e-3, u.size)
    assert H.check_representable(u, y).ok


def test_non_monotone_loading_curve_is_an_error(rng):
    u = excitation(4000)
    y = np.sin(2.0 * u) + rng.normal(0, 1e-3, u.size)
    with pytest.raises(H.UnrepresentableDataError, match="non-monotone-branch"):
        H.PrandtlIshlinskii().fit(u, y)


def test_butterfly_loop_is_reported(rng):
    """Piezo-like butterfly: y = |F_r[u]| crosses itself around u = 0."""
    u = excitation(4000)
    z, _ = H.play_operator(u, [0.5])
    y = np.abs(z[:, 0]) + rng.normal(0, 1e-3, u.size)
    report = H.check_representable(u, y)
    codes = {f.code for f in report.errors}
    assert codes & {"non-monotone-branch", "crossing-loops", "decreasing"}
    with pytest.raises(H.UnrepresentableDataError):
        H.ModifiedPrandtlIshlinskii().fit(u, y)


def test_inverted_loop_is_reported(rng):
    """Output leads the input (clockwise loop): y = u + 0.3 * stop, stop = u - play."""
    u = excitation(4000)
    z, _ = H.play_operator(u, [0.4])
    y = u + 0.3 * (u - z[:, 0]) + rng.normal(0, 1e-3, u.size)
    report = H.check_representable(u, y)
    assert "inverted-loop" in {f.code for f in report.errors}


def test_rate_dependence_is_a_warning(rng):
    """A first-order lag (tau = 50 ms) driven at two very different speeds."""
    t_s = np.arange(20000) * 1e-3
    slow = 2.0 * np.sin(2 * np.pi * 0.05 * t_s[:10000])
    fast = 2.0 * np.sin(2 * np.pi * 2.0 * t_s[10000:])
    u = np.concatenate([slow, fast])
    y = np.empty_like(u)
    y[0] = u[0]
    alpha = 1e-3 / 0.05
    for k in range(1, u.size):
        y[k] = y[k - 1] + alpha * (u[k] - y[k - 1])
    y += rng.normal(0, 1e-4, u.size)
    report = H.check_representable(u, y, t_s=t_s)
    assert "rate-dependent" in {f.code for f in report.findings}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        H.PrandtlIshlinskii(n_operators=8, check="warn").fit(u, y, t_s=t_s)
    assert any(issubclass(w.category, H.HysteresisDataWarning) and "rate" in str(w.message) for w in caught)


def test_decreasing_map_is_an_error(rng):
    u = excitation(2000)
    y = -PI.evaluate(u, PI.virgin_state(u[0]))
    with pytest.raises(H.UnrepresentableDataError, match="decreases"):
        H.PrandtlIshlinskii().fit(u, y)


# ----- model choice -----------------------------------------------------------------------------


def test_select_model_prefers_asymmetric_model_on_asymmetric_data(rng):
    """Data with a loop that widens with the input: the modified PI should win on held-out
    data, and the reason says why."""
    u = excitation(12000)
    z, _ = H.play_operator(u, [0.3, 0.6])
    width = 1.0 + 0.4 * np.tanh(u)
    y = 0.4 * u + 0.05 * u**2 / 3 + 0.5 * u - 0.15 * width * (u - 0.5 * (z[:, 0] + z[:, 1])) + rng.normal(0, 1e-3, u.size)
    sel = H.select_model(u, y, holdout_fraction=0.3)
    chosen = sel.results[sel.chosen]
    assert chosen.candidate.kind == "modified-pi"
    assert "held-out" in sel.reason
    best_pi = min(r.holdout_rmse for r in sel.results if r.candidate.kind == "pi")
    assert chosen.holdout_rmse < best_pi
    assert sel.model.fit_metrics_.n_samples == u.size  # refitted on everything
    frame = sel.to_frame()
    assert len(frame) == len(sel.results)


def test_select_model_prefers_small_model_when_equal(rng):
    u = excitation(6000)
    y = PI.evaluate(u, PI.virgin_state(u[0])) + rng.normal(0, 1e-3, u.size)
    cands = [H.Candidate("pi", (("n_operators", 3), ("thresholds", [0.4, 0.8]))), H.Candidate("pi", (("n_operators", 24),))]
    sel = H.select_model(u, y, candidates=cands, parsimony=0.05)
    assert sel.chosen == 0
