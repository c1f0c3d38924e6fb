"""IDIM-LS identification of a 1-DOF axis (ident.idim; Gautier & Janot's inverse-dynamics identification).

Every log here is this file's own synthetic truth: a mass/inertia with viscous and Coulomb
friction and a constant torque offset, under a discrete PD position controller at 1 kHz (a
zero-order-hold torque, logged at the instant it is computed, hence ``torque_delay_s = dt/2``),
integrated by RK4 with 4 sub-steps, position read through a quantising incremental encoder.
Coulomb friction is ``F_c·tanh(q̇/0.01)``, smooth for the integrator, equal to F_c·sign(q̇) to
1e-16 above the velocity threshold the identification uses.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from dhcvt.hysteresis.errors import NotFittedError
from dhcvt.ident.errors import IdentificationError, InvalidParameterError
from dhcvt.ident.idim import (
    IDIMResult,
    IllConditionedWarning,
    InverseDynamicsIdentifier,
    choose_cutoff_hz,
)

DT_S = 1e-3
TRUTH = {"inertia": 0.012, "viscous": 0.04, "coulomb": 0.15, "offset": 0.05}


def simulate_pd_log(
    rng: np.random.Generator,
    *,
    inertia=0.012,
    viscous_pos=0.04,
    viscous_neg=0.04,
    coulomb_pos=0.15,
    coulomb_neg=0.15,
    offset=0.05,
    duration_s=20.0,
    counts_per_rev=16384,
    amplitude_rad=1.0,
    freqs_hz=(0.3, 0.9, 2.1),
    kp=2.0,
    kd=0.12,
):
    """(t_s, measured angle rad, logged torque N·m) of a PD-controlled axis."""
    n = int(round(duration_s / DT_S))
    t = np.arange(n) * DT_S
    phases = rng.uniform(0, 2 * np.pi, len(freqs_hz))
    amps = [amplitude_rad / (k + 1) for k in range(len(freqs_hz))]
    q_ref = sum(a * np.sin(2 * np.pi * f * t + p) for a, f, p in zip(amps, freqs_hz, phases, strict=True))
    w_ref = sum(a * 2 * np.pi * f * np.cos(2 * np.pi * f * t + p) for a, f, p in zip(amps, freqs_hz, phases, strict=True))
    step = 2 * math.pi / counts_per_rev
    sub = rng.uniform()
    eps = 0.01

    def acc(w: float, tau: float) -> float:
        s = math.tanh(w / eps)
        fr = (viscous_pos if w > 0 else viscous_neg) * w + (coulomb_pos if s > 0 else coulomb_neg) * s
        return (tau - fr - offset) / inertia

    q, w = float(q_ref[0]), float(w_ref[0])
    h = DT_S / 4
    q_meas = np.empty(n)
    tau_log = np.empty(n)
    prev = None
    for k in range(n):
        qm = math.floor(q / step + sub) * step
        wm = 0.0 if prev is None else (qm - prev) / DT_S
        prev = qm
        tau = kp * (q_ref[k] - qm) + kd * (w_ref[k] - wm) + offset
        q_meas[k], tau_log[k] = qm, tau
        for _ in range(4):
            k1w = acc(w, tau)
            k2w = acc(w + 0.5 * h * k1w, tau)
            k3w = acc(w + 0.5 * h * k2w, tau)
            k4w = acc(w + h * k3w, tau)
            q += h / 6 * (w + 2 * (w + 0.5 * h * k1w) + 2 * (w + 0.5 * h * k2w) + (w + h * k3w))
            w += h / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
    return t, q_meas, tau_log


@pytest.fixture(scope="module")
def logs():
    """Two independent logs (fit, validation) with the symmetric truth, 16384 counts/rev."""
    rng = np.random.default_rng(20261213)
    return simulate_pd_log(rng), simulate_pd_log(rng)


def test_forward_model_matches_simulated_torque(logs):
    """Stage 1: the model at the true parameters explains the logged torque (filtered)."""
    t, q, tau = logs[0]
    est = InverseDynamicsIdentifier(torque_delay_s=DT_S / 2).fit(t, q, tau)
    est.theta_ = np.array([TRUTH[n] for n in est.result_.parameter_names])
    assert est.relative_error(t, q, tau) < 0.02


def test_recovers_parameters_within_one_percent(logs):
    """Stage 2: J, F_v, F_c and the offset within 1% from a quantised closed-loop log."""
    t, q, tau = logs[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error", IllConditionedWarning)
        est = InverseDynamicsIdentifier(torque_delay_s=DT_S / 2).fit(t, q, tau)
    r = est.result_
    for name, true in TRUTH.items():
        assert r.value(name) == pytest.approx(true, rel=0.01), name
    # The data-driven cut-off is above the motion's band (≥ 2×) and reported.
    assert r.cutoff_hz >= 2 * r.dynamics_bandwidth_hz
    assert 0 < r.relative_error < 0.05
    assert r.relative_error <= r.ols_relative_error * 1.05
    for (lo, hi), v in zip(r.ci95, r.values, strict=True):
        assert lo < v < hi


def test_cross_validation_on_second_log(logs):
    (t, q, tau), (t2, q2, tau2) = logs
    est = InverseDynamicsIdentifier(torque_delay_s=DT_S / 2).fit(t, q, tau)
    r = est.validate(t2, q2, tau2)
    assert r.validation_relative_error is not None
    assert r.validation_relative_error < 2 * r.relative_error + 0.01
    # A wrong model does worse on the validation log than the fitted one.
    est_bad = InverseDynamicsIdentifier(torque_delay_s=DT_S / 2).fit(t, q, tau)
    est_bad.theta_ = est_bad.theta_ * np.array([1.3, 0.5, 1.3, 1.0])
    assert est_bad.relative_error(t2, q2, tau2) > 1.5 * r.validation_relative_error
    assert est.score(t2, q2, tau2) == pytest.approx(1 - r.validation_relative_error)


def test_asymmetric_recovers_different_directions(rng):
    t, q, tau = simulate_pd_log(
        rng, viscous_pos=0.05, viscous_neg=0.03, coulomb_pos=0.2, coulomb_neg=0.1, offset=0.0
    )
    r = InverseDynamicsIdentifier(asymmetric=True, torque_delay_s=DT_S / 2).fit(t, q, tau).result_
    assert r.value("inertia") == pytest.approx(0.012, rel=0.01)
    assert r.value("viscous_positive") == pytest.approx(0.05, rel=0.03)
    assert r.value("viscous_negative") == pytest.approx(0.03, rel=0.03)
    assert r.value("coulomb_positive") == pytest.approx(0.2, rel=0.02)
    assert r.value("coulomb_negative") == pytest.approx(0.1, rel=0.02)
    doc = r.to_json_dict()
    assert doc["coulomb"]["positive"]["value"] == r.value("coulomb_positive")
    assert doc["coulomb"]["value"] == pytest.approx(0.15, rel=0.02)
    assert doc["offset"]["fixed"] is True


def test_almost_no_motion_warns_and_names_the_parameter(rng):
    # Reference 0.06 rad peak: the axis barely leaves the Coulomb stick band (F_c/k_p = 0.075 rad).
    t, q, tau = simulate_pd_log(rng, amplitude_rad=0.06, counts_per_rev=2000, duration_s=10.0)
    with pytest.warns(IllConditionedWarning, match="'viscous'"):
        InverseDynamicsIdentifier(torque_delay_s=DT_S / 2).fit(t, q, tau)


def test_one_direction_only_names_coulomb_and_offset():
    """A constant-velocity run one way: sign(q̇) ≡ 1 duplicates the offset column."""
    t = np.arange(0, 5, DT_S)
    q = 2.0 * t + 0.1 * np.sin(2 * np.pi * 1.3 * t)
    qd = 2.0 + 0.1 * 2 * np.pi * 1.3 * np.cos(2 * np.pi * 1.3 * t)
    qdd = -0.1 * (2 * np.pi * 1.3) ** 2 * np.sin(2 * np.pi * 1.3 * t)
    tau = 0.01 * qdd + 0.05 * qd + 0.1 * np.sign(qd) + 0.02
    with pytest.warns(IllConditionedWarning, match="'coulomb'.*'offset'|'offset'.*'coulomb'"):
        InverseDynamicsIdentifier(cutoff_hz=20.0).fit(t, q, tau)


def test_stribeck_option_recovers_static_level(rng):
    t = np.arange(0, 20, DT_S)
    q = 3.0 * np.sin(2 * np.pi * 0.25 * t) + 0.5 * np.sin(2 * np.pi * 1.1 * t)
    qd = np.gradient(q, t)
    qdd = np.gradient(qd, t)
    v_s = 0.8
    fric = np.sign(qd) * (0.1 + (0.25 - 0.1) * np.exp(-((qd / v_s) ** 2))) + 0.03 * qd
    tau = 0.02 * qdd + fric + 0.01
    r = InverseDynamicsIdentifier(stribeck=True, cutoff_hz=10.0).fit(t, q, tau).result_
    assert r.stribeck_velocity == pytest.approx(v_s, rel=0.05)
    assert r.value("static") == pytest.approx(0.25, rel=0.03)
    assert r.value("coulomb") == pytest.approx(0.1, rel=0.03)
    assert r.value("inertia") == pytest.approx(0.02, rel=0.01)


def test_result_round_trip_and_json_keys(logs):
    t, q, tau = logs[0]
    r = InverseDynamicsIdentifier(torque_delay_s=DT_S / 2).fit(t, q, tau).result_
    assert IDIMResult.from_dict(r.to_dict()) == r
    doc = r.to_json_dict()
    for key in ("inertia", "viscous", "coulomb", "offset"):
        lo, hi = doc[key]["ci95"]
        assert lo < doc[key]["value"] < hi
    assert doc["units"]["inertia"] == "kg·m²"
    assert doc["relative_error"] == r.relative_error
    assert "relative_error" in doc["validation"]
    frame = r.to_frame()
    assert list(frame.index) == list(r.parameter_names)
    # Friction curve: odd with the offset excluded (symmetric model).
    v = np.linspace(0.1, 3, 7)
    np.testing.assert_allclose(r.friction(v), -r.friction(-v))


def test_linear_axis_units(logs):
    t, q, tau = logs[0]
    r = InverseDynamicsIdentifier(axis="linear", torque_delay_s=DT_S / 2).fit(t, q, tau).result_
    assert r.units["inertia"] == "kg" and r.units["viscous"] == "N·s/m" and r.units["position"] == "m"


def test_choose_cutoff_between_motion_and_noise(logs):
    t, q, _ = logs[0]
    fc, dyn, noise = choose_cutoff_hz(t, q)
    assert dyn < fc <= noise
    assert dyn >= 2.1  # the highest reference harmonic is at 2.1 Hz


@pytest.mark.parametrize(
    "mutate, exc, match",
    [
        (lambda t, q, tau: (t[:50], q[:50], tau[:50]), IdentificationError, "too short"),
        (lambda t, q, tau: (t[::-1], q, tau), InvalidParameterError, "strictly increasing"),
        (lambda t, q, tau: (t, np.where(np.arange(q.size) == 7, np.nan, q), tau), InvalidParameterError, "position contains NaN"),
        (lambda t, q, tau: (t, q, np.where(np.arange(q.size) == 7, np.inf, tau)), InvalidParameterError, "torque contains NaN"),
        (lambda t, q, tau: (t, q, tau[:-1]), InvalidParameterError, "torque has"),
        (lambda t, q, tau: (np.cumsum(DT_S * (1 + 0.1 * (np.arange(t.size) % 2))), q, tau), InvalidParameterError, "uniformly"),
        (lambda t, q, tau: (t, np.zeros_like(q), tau), IdentificationError, "too little motion"),
    ],
)
def test_bad_input_named(mutate, exc, match):
    t = np.arange(0, 2, DT_S)
    q = np.sin(2 * np.pi * t)
    tau = np.cos(2 * np.pi * t)
    with pytest.raises(exc, match=match):
        InverseDynamicsIdentifier().fit(*mutate(t, q, tau))


def test_bad_hyperparameters_named():
    t = np.arange(0, 2, DT_S)
    q = np.sin(2 * np.pi * t)
    with pytest.raises(InvalidParameterError, match="cutoff_hz"):
        InverseDynamicsIdentifier(cutoff_hz=-1.0).fit(t, q, q)
    with pytest.raises(InvalidParameterError, match="axis"):
        InverseDynamicsIdentifier(axis="planar").fit(t, q, q)
    with pytest.raises(TypeError):
        InverseDynamicsIdentifier(cutof_hz=3.0)  # type: ignore[call-arg]


def test_predict_before_fit_raises():
    with pytest.raises(NotFittedError, match="fit"):
        InverseDynamicsIdentifier().predict(np.arange(100) * DT_S, np.zeros(100))


def test_predict_reproduces_the_filtered_torque(logs):
    from scipy.signal import butter, filtfilt

    t, q, tau = logs[0]
    est = InverseDynamicsIdentifier(torque_delay_s=DT_S / 2).fit(t, q, tau)
    pred = est.predict(t, q)
    b, a = butter(4, est.result_.cutoff_hz / 500.0)
    tau_f = np.interp(t - DT_S / 2, t, filtfilt(b, a, tau))
    inner = slice(1000, -1000)
    err = np.linalg.norm((pred - tau_f)[inner]) / np.linalg.norm(tau_f[inner])
    # unfiltered sign(q̇) at reversals differs from the filtered torque there: a few % overall
    assert err < 0.1
    assert err < 0.5 * np.linalg.norm(tau_f[inner] - tau_f[inner].mean()) / np.linalg.norm(tau_f[inner])
