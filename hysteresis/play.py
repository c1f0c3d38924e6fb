"""Play (backlash) operators with explicit state, and the compiled kernels built on them.

Every model of this package is written as a sum of *channels*. A channel is a play operator
applied to the input clipped to a window,

.. math::

    x_k = \\min(\\max(u_k, \\ell_c), h_c), \\qquad
    z_{c,k} = \\max\\bigl(x_k - r_c,\\ \\min(x_k + r_c,\\ z_{c,k-1})\\bigr),

and the model output is :math:`y_k = o + \\sum_c w_c z_{c,k}`. The play update is the discrete
form of Krasnosel'skii-Pokrovskii's play (Brokate & Sprekels 1996, ch. 2; Gu et al., report ref.
"Guo-Ying Gu, 2012"). A classical PI model has one unbounded window (:math:`\\ell=-\\infty, h=+\\infty`) per
threshold; a channel with threshold 0 is the (clipped) input itself, which is how the
piecewise-linear monotone input function of the modified model is written.

Array convention: a signal is shape ``(n_samples,)``; a state is shape ``(n_channels,)`` and
holds the play outputs after the last sample. Rate-independent models take no time argument.

The modified PI model also uses channels of the form
:math:`B_c(u)\\,(F_{r_c}[u] - u) = -B_c(u) E_{r_c}[u]`, a stop operator :math:`E_r` modulated by a
piecewise-linear hat of the input (see :mod:`hysteresis.parameters`).

The KP Preisach model (:mod:`hysteresis.preisach_parameters`) is also a sum of such channels
(a KP kernel is the play of a window), so it runs on the same kernels. The generalized PI
model uses *generalized* plays, :math:`z_k = \\max(\\gamma_l(u_k) - r, \\min(\\gamma_r(u_k) + r, z_{k-1}))`
on two envelope functions (:mod:`hysteresis.envelope`), with kernels of their own below; the
bracketing inverse serves both kinds (an empty envelope array selects the packed channels).

The compiled kernels (numba, ``cache=True``) are private: the estimators and the compensator in
this package are their public face. Channel parameters are packed in one C-contiguous array
``P`` of shape ``(8, n_channels)`` (rows: window low, window high, threshold, weight, kappa,
hat low, hat peak, hat high) so a call unboxes few arguments. The ``_forward`` and
``_channel_matrix`` fast paths read only the first four rows (plain plays, no hat).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dhcvt.hysteresis.errors import InvalidParameterError

ROW_LO = 0
ROW_HI = 1
ROW_R = 2
ROW_W = 3

__all__ = ["load_fit_kernels", "play_operator", "pack_channels"]


@njit(cache=True, inline="always")
def _play(x, r, z):
    # z_k = max(x - r, min(x + r, z_{k-1}))
    a = x + r
    if z < a:
        a = z
    b = x - r
    if a > b:
        return a
    return b


@njit(cache=True, inline="always")
def _clip(u, lo, hi):
    if u < lo:
        return lo
    if u > hi:
        return hi
    return u


@njit(cache=True)
def _play_matrix(u, thresholds, z):
    """Outputs of many plays on one input; ``z`` (n_operators,) is advanced in place."""
    n = u.shape[0]
    m = thresholds.shape[0]
    out = np.empty((n, m))
    for k in range(n):
        x = u[k]
        for i in range(m):
            zi = _play(x, thresholds[i], z[i])
            z[i] = zi
            out[k, i] = zi
    return out


@njit(cache=True)
def _channel_matrix(u, P, z):
    """Channel outputs z_{c,k} for all samples, shape (n, m); ``z`` advanced in place."""
    n = u.shape[0]
    m = P.shape[1]
    out = np.empty((n, m))
    for k in range(n):
        uk = u[k]
        for c in range(m):
            x = _clip(uk, P[0, c], P[1, c])
            zc = _play(x, P[2, c], z[c])
            z[c] = zc
            out[k, c] = zc
    return out


@njit(cache=True)
def _forward(u, P, offset, z):
    """Model output y_k = offset + sum_c w_c z_{c,k}; ``z`` advanced in place."""
    n = u.shape[0]
    m = P.shape[1]
    y = np.empty(n)
    for k in range(n):
        uk = u[k]
        s = 0.0
        for c in range(m):
            x = _clip(uk, P[0, c], P[1, c])
            zc = _play(x, P[2, c], z[c])
            z[c] = zc
            s += P[3, c] * zc
        y[k] = offset + s
    return y


@njit(cache=True, inline="always")
def _hat(u, a, p, b):
    # piecewise-linear hat: 0 outside [a, b], 1 at p; an infinite a (b) makes it 1 below (above) p
    if u <= p:
        if a == -np.inf:
            return 1.0
        if u <= a:
            return 0.0
        return (u - a) / (p - a)
    if b == np.inf:
        return 1.0
    if u >= b:
        return 0.0
    return (b - u) / (b - p)


@njit(cache=True)
def _gchannel_matrix(u, P, z):
    """General channel values v_{c,k} = hat_c(u_k) (z_{c,k} - kappa_c u_k), shape (n, m)."""
    n = u.shape[0]
    m = P.shape[1]
    out = np.empty((n, m))
    for k in range(n):
        uk = u[k]
        for c in range(m):
            x = _clip(uk, P[0, c], P[1, c])
            zc = _play(x, P[2, c], z[c])
            z[c] = zc
            out[k, c] = (zc - P[4, c] * uk) * _hat(uk, P[5, c], P[6, c], P[7, c])
    return out


@njit(cache=True)
def _gforward(u, P, offset, z):
    """General model output y_k = offset + sum_c w_c v_{c,k}; ``z`` advanced in place."""
    n = u.shape[0]
    m = P.shape[1]
    y = np.empty(n)
    for k in range(n):
        uk = u[k]
        s = 0.0
        for c in range(m):
            x = _clip(uk, P[0, c], P[1, c])
            zc = _play(x, P[2, c], z[c])
            z[c] = zc
            s += P[3, c] * ((zc - P[4, c] * uk) * _hat(uk, P[5, c], P[6, c], P[7, c]))
        y[k] = offset + s
    return y


@njit(cache=True, inline="always")
def _next_output(u, P, offset, z):
    """Next-step map: output if the next input were ``u``, state left unchanged.

    Consecutive channels with the same hat share one evaluation of it (same value, fewer
    divisions: the bracketing inverse calls this ~10 times per step).
    """
    m = P.shape[1]
    s = 0.0
    ha = np.nan
    hp = np.nan
    hb = np.nan
    h = 1.0
    for c in range(m):
        x = _clip(u, P[0, c], P[1, c])
        zc = _play(x, P[2, c], z[c])
        if P[5, c] != ha or P[6, c] != hp or P[7, c] != hb:
            ha = P[5, c]
            hp = P[6, c]
            hb = P[7, c]
            h = _hat(u, ha, hp, hb)
        s += P[3, c] * ((zc - P[4, c] * u) * h)
    return offset + s


@njit(cache=True, inline="always")
def _commit(u, P, z):
    m = P.shape[1]
    for c in range(m):
        x = _clip(u, P[0, c], P[1, c])
        z[c] = _play(x, P[2, c], z[c])


# --- generalized play operators (generalized Prandtl-Ishlinskii model) ----------------------
#
# E (shape (10,)) holds the loading envelope gamma_l (E[0:5]) and the unloading envelope
# gamma_r (E[5:10]), each as (a0, a1, a2, a3, a4) meaning
#   a0 tanh(a1 u + a2) + a3      when a0 != 0   (Al Janaideh, Rakheja & Su 2011, tanh form)
#   a3 + a4 u                    when a0 == 0   (affine form)
# Channel c of a generalized PI model (P row 2: threshold r_c, row 3: weight w_c):
#   c = 0 (r_0 = 0): the direct term (gamma_l(u) + gamma_r(u)) / 2
#   c >= 1:          z_c = max(gamma_l(u) - r_c, min(gamma_r(u) + r_c, z_c))


@njit(cache=True, inline="always")
def _envelope(u, E, o):
    a0 = E[o]
    if a0 != 0.0:
        return a0 * np.tanh(E[o + 1] * u + E[o + 2]) + E[o + 3]
    return E[o + 3] + E[o + 4] * u


@njit(cache=True, inline="always")
def _envelope_inverse(v, E, o):
    a0 = E[o]
    if a0 != 0.0:
        return (np.arctanh((v - E[o + 3]) / a0) - E[o + 2]) / E[o + 1]
    return (v - E[o + 3]) / E[o + 4]


@njit(cache=True, inline="always")
def _gplay(gl, gr, r, z):
    # z_k = max(gamma_l(u_k) - r, min(gamma_r(u_k) + r, z_{k-1}))
    a = gr + r
    if z < a:
        a = z
    b = gl - r
    if a > b:
        return a
    return b


@njit(cache=True)
def _gpi_channel_matrix(u, P, E, z):
    """Generalized PI channel outputs for all samples, shape (n, m); ``z`` advanced in place."""
    n = u.shape[0]
    m = P.shape[1]
    out = np.empty((n, m))
    for k in range(n):
        gl = _envelope(u[k], E, 0)
        gr = _envelope(u[k], E, 5)
        z[0] = 0.5 * (gl + gr)
        out[k, 0] = z[0]
        for c in range(1, m):
            zc = _gplay(gl, gr, P[2, c], z[c])
            z[c] = zc
            out[k, c] = zc
    return out


@njit(cache=True)
def _gpi_forward(u, P, E, offset, z):
    """Generalized PI output y_k = offset + sum_c w_c z_{c,k}; ``z`` advanced in place."""
    n = u.shape[0]
    m = P.shape[1]
    y = np.empty(n)
    for k in range(n):
        gl = _envelope(u[k], E, 0)
        gr = _envelope(u[k], E, 5)
        z[0] = 0.5 * (gl + gr)
        s = P[3, 0] * z[0]
        for c in range(1, m):
            zc = _gplay(gl, gr, P[2, c], z[c])
            z[c] = zc
            s += P[3, c] * zc
        y[k] = offset + s
    return y


@njit(cache=True, inline="always")
def _gpi_next_output(u, P, E, offset, z):
    """Generalized PI next-step map (state unchanged): strictly increasing in u when
    w_0 > 0, w_c >= 0 and both envelopes are strictly increasing."""
    m = P.shape[1]
    gl = _envelope(u, E, 0)
    gr = _envelope(u, E, 5)
    s = P[3, 0] * (0.5 * (gl + gr))
    for c in range(1, m):
        s += P[3, c] * _gplay(gl, gr, P[2, c], z[c])
    return offset + s


@njit(cache=True, inline="always")
def _gpi_commit(u, P, E, z):
    m = P.shape[1]
    gl = _envelope(u, E, 0)
    gr = _envelope(u, E, 5)
    z[0] = 0.5 * (gl + gr)
    for c in range(1, m):
        z[c] = _gplay(gl, gr, P[2, c], z[c])


@njit(cache=True)
def _any_next_output(u, P, E, offset, z):
    if E.shape[0] == 0:
        return _next_output(u, P, offset, z)
    return _gpi_next_output(u, P, E, offset, z)


@njit(cache=True)
def _any_commit(u, P, E, z):
    if E.shape[0] == 0:
        _commit(u, P, z)
    else:
        _gpi_commit(u, P, E, z)



@njit(cache=True)
def _illinois(target, P, E, offset, z, a, fa, b, fb, tol):
    """Illinois regula falsi on a bracket [a, b] with fa < 0 < fb (residuals f - target)."""
    side = 0
    for _ in range(200):
        c = (a * fb - b * fa) / (fb - fa)
        if not (c > a and c < b):
            c = 0.5 * (a + b)
            if not (c > a and c < b):
                break
        fc = _any_next_output(c, P, E, offset, z) - target
        if fc == 0.0 or abs(fc) <= tol:
            return c
        if fc < 0.0:
            a = c
            fa = fc
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b = c
            fb = fc
            if side == 1:
                fa *= 0.5
            side = 1
    # bracket collapsed to adjacent doubles: return the end with the smaller residual
    if -fa <= fb:
        return a
    return b


@njit(cache=True)
def _bracket_solve(target, P, E, offset, z, u_lo, u_hi, tol, slope_ref, flag):
    """Solve next_output(u) = target on [u_lo, u_hi] by bracketing.

    ``E`` is empty for the packed-channel models (classical, modified PI, KP Preisach) and
    holds the two envelopes of a generalized PI model otherwise (see :func:`_gpi_next_output`).

    The next-step map f is continuous and strictly increasing for the models of this package
    (piecewise linear for the classical PI, piecewise quadratic for the modified PI), so the
    root is unique. ``flag[1]`` holds the previous command (NaN if unknown): the bracket is
    then grown from it, in steps |f(u_prev) - target| / slope_ref times 1, 4, 16, ... towards
    the target, else it is the whole range; the root is then found by Illinois regula falsi
    to |f(u) - target| <= tol. ``flag[0]`` is set to 1.0 when the target lies outside
    [f(u_lo), f(u_hi)] by more than tol (the command is then clamped to the range end).
    """
    u_prev = flag[1]
    if u_prev == u_prev and u_prev >= u_lo and u_prev <= u_hi:
        f0 = _any_next_output(u_prev, P, E, offset, z) - target
        if f0 == 0.0:
            flag[0] = 0.0
            return u_prev
        h = abs(f0) / slope_ref
        a = u_prev
        fa = f0
        if f0 < 0.0:
            while True:
                b = a + h
                if b >= u_hi:
                    b = u_hi
                fb = _any_next_output(b, P, E, offset, z) - target
                if fb >= 0.0:
                    break
                if b == u_hi:
                    flag[0] = 1.0 if -fb > tol else 0.0
                    return u_hi
                a = b
                fa = fb
                h *= 4.0
            if fb == 0.0:
                flag[0] = 0.0
                return b
            flag[0] = 0.0
            return _illinois(target, P, E, offset, z, a, fa, b, fb, tol)
        b = a
        fb = fa
        while True:
            a = b - h
            if a <= u_lo:
                a = u_lo
            fa = _any_next_output(a, P, E, offset, z) - target
            if fa <= 0.0:
                break
            if a == u_lo:
                flag[0] = 1.0 if fa > tol else 0.0
                return u_lo
            b = a
            fb = fa
            h *= 4.0
        flag[0] = 0.0
        if fa == 0.0:
            return a
        return _illinois(target, P, E, offset, z, a, fa, b, fb, tol)
    f_lo = _any_next_output(u_lo, P, E, offset, z) - target
    if f_lo >= 0.0:
        flag[0] = 1.0 if f_lo > tol else 0.0
        return u_lo
    f_hi = _any_next_output(u_hi, P, E, offset, z) - target
    if f_hi <= 0.0:
        flag[0] = 1.0 if -f_hi > tol else 0.0
        return u_hi
    flag[0] = 0.0
    return _illinois(target, P, E, offset, z, u_lo, f_lo, u_hi, f_hi, tol)


@njit(cache=True)
def _bracket_step(target, P, E, offset, z, u_lo, u_hi, tol, slope_ref, flag):
    u = _bracket_solve(target, P, E, offset, z, u_lo, u_hi, tol, slope_ref, flag)
    _any_commit(u, P, E, z)
    flag[1] = u
    return u


@njit(cache=True)
def _bracket_apply(targets, P, E, offset, z, u_lo, u_hi, tol, slope_ref, flag, clamped):
    n = targets.shape[0]
    out = np.empty(n)
    for k in range(n):
        u = _bracket_solve(targets[k], P, E, offset, z, u_lo, u_hi, tol, slope_ref, flag)
        _any_commit(u, P, E, z)
        flag[1] = u
        out[k] = u
        clamped[k] = flag[0] != 0.0
    return out


@njit(cache=True, inline="always")
def _analytic_solve(target, Q, offset, z, u_lo, u_hi, flag):
    """Analytic inverse of a classical PI model, from the *forward* play states ``z``.

    ``Q`` rows: forward thresholds r_i (r_0 = 0), forward weights w_i, inverse thresholds r'_i,
    inverse weights w'_i. The inverse play states follow from the forward ones
    (Brokate & Sprekels 1996, sec. 2.5; Al Janaideh & Krejci 2013):
    z'_i = W_i z_i + sum_{j>i} w_j z_j with W_i = sum_{j<=i} w_j. The command is
    u = sum_i w'_i F_{r'_i}[y - offset], clamped to [u_lo, u_hi].
    """
    n = Q.shape[1]
    v = target - offset
    # suffix sums S_i = sum_{j>i} w_j z_j, walking backwards
    s_after = 0.0
    for i in range(n - 1, -1, -1):
        flag[1 + i] = s_after
        s_after += Q[1, i] * z[i]
    W = 0.0
    u = 0.0
    for i in range(n):
        W += Q[1, i]
        zi_inv = W * z[i] + flag[1 + i]
        u += Q[3, i] * _play(v, Q[2, i], zi_inv)
    if u < u_lo:
        flag[0] = 1.0
        return u_lo
    if u > u_hi:
        flag[0] = 1.0
        return u_hi
    flag[0] = 0.0
    return u


@njit(cache=True, inline="always")
def _analytic_commit(u, Q, z):
    n = Q.shape[1]
    for i in range(n):
        z[i] = _play(u, Q[0, i], z[i])


@njit(cache=True)
def _analytic_step(target, Q, offset, z, u_lo, u_hi, flag):
    u = _analytic_solve(target, Q, offset, z, u_lo, u_hi, flag)
    _analytic_commit(u, Q, z)
    return u


@njit(cache=True)
def _analytic_apply(targets, Q, offset, z, u_lo, u_hi, clamped):
    n = targets.shape[0]
    out = np.empty(n)
    flag = np.zeros(1 + Q.shape[1])
    for k in range(n):
        u = _analytic_solve(targets[k], Q, offset, z, u_lo, u_hi, flag)
        _analytic_commit(u, Q, z)
        out[k] = u
        clamped[k] = flag[0] != 0.0
    return out


@njit(cache=True, inline="always")
def _gpi_analytic_solve(target, Q, E, offset, z, u_lo, u_hi, v_lo, v_hi, flag):
    """Analytic inverse of a symmetric generalized PI model (gamma_l = gamma_r = gamma).

    The model is the classical PI of gamma(u), so its inverse is gamma^{-1} after the inverse
    PI (Al Janaideh, Rakheja & Su 2011): v = PI^{-1}[y] from the forward play states, clamped
    to [v_lo, v_hi] = [gamma(u_lo), gamma(u_hi)], then u = gamma^{-1}(v). Returns (u, v).
    """
    v = _analytic_solve(target, Q, offset, z, v_lo, v_hi, flag)
    if v <= v_lo:
        return u_lo, v
    if v >= v_hi:
        return u_hi, v
    u = _envelope_inverse(v, E, 0)
    if u < u_lo:
        u = u_lo
    elif u > u_hi:
        u = u_hi
    return u, v


@njit(cache=True)
def _gpi_analytic_step(target, Q, E, offset, z, u_lo, u_hi, v_lo, v_hi, flag):
    u, v = _gpi_analytic_solve(target, Q, E, offset, z, u_lo, u_hi, v_lo, v_hi, flag)
    _analytic_commit(v, Q, z)
    return u


@njit(cache=True)
def _gpi_analytic_apply(targets, Q, E, offset, z, u_lo, u_hi, v_lo, v_hi, clamped):
    n = targets.shape[0]
    out = np.empty(n)
    flag = np.zeros(1 + Q.shape[1])
    for k in range(n):
        u, v = _gpi_analytic_solve(targets[k], Q, E, offset, z, u_lo, u_hi, v_lo, v_hi, flag)
        _analytic_commit(v, Q, z)
        out[k] = u
        clamped[k] = flag[0] != 0.0
    return out


def load_fit_kernels() -> None:
    """Load the kernels that the model fits and forward runs call, in this process.

    numba loads a compiled kernel (from its on-disk cache, else by compiling it) on the first
    call of each argument type, once per process. The fits of the model choice call the plain
    and general channel matrices and forward runs, and the generalized PI ones (their inputs
    contiguous, or a strided view); calling each once here on a two-sample input loads them all,
    so that worker processes forked afterwards inherit them instead of each loading its own
    copy (:mod:`dhcvt.validation.workers`). Nothing else changes: the kernels give the same
    results whether loaded here or on first use.
    """
    u = np.zeros(2)
    strided = np.zeros(4)[::2]
    P = pack_channels(np.array([-np.inf]), np.array([np.inf]), np.zeros(1), np.ones(1))
    E = np.zeros(10)  # two linear envelopes (packed as in GeneralizedPIParameters.envelope_array)
    _channel_matrix(u, P, np.zeros(1))
    _forward(u, P, 0.0, np.zeros(1))
    _gchannel_matrix(u, P, np.zeros(1))
    _gforward(u, P, 0.0, np.zeros(1))
    for x in (u, strided):
        _gpi_channel_matrix(x, P, E, np.zeros(1))
    _gpi_forward(u, P, E, 0.0, np.zeros(1))


def pack_channels(
    window_lo: np.ndarray,
    window_hi: np.ndarray,
    thresholds: np.ndarray,
    weights: np.ndarray,
    kappa: np.ndarray | None = None,
    hat_lo: np.ndarray | None = None,
    hat_peak: np.ndarray | None = None,
    hat_hi: np.ndarray | None = None,
) -> np.ndarray:
    """Pack channel parameters into the ``(8, n_channels)`` array the kernels take.

    Channel c contributes :math:`w_c\\, B_c(u) (F_{r_c}[\\min(\\max(u, \\ell_c), h_c)] - \\kappa_c u)`.

    Parameters
    ----------
    window_lo, window_hi : array_like, shape (n_channels,)
        Input window of each channel, in input units (``-inf``/``+inf`` for unbounded).
    thresholds : array_like, shape (n_channels,)
        Play thresholds r_c >= 0, in input units.
    weights : array_like, shape (n_channels,)
        Weights w_c, in output units per input unit.
    kappa : array_like, optional
        0 (play) or 1 (play minus input, i.e. minus the stop operator); default 0.
    hat_lo, hat_peak, hat_hi : array_like, optional
        Modulating hat B_c: 0 outside [hat_lo, hat_hi], 1 at hat_peak, linear between; an
        infinite end makes it 1 beyond the peak on that side. Default: B_c = 1.
    """
    n = np.asarray(thresholds).size
    kappa = np.zeros(n) if kappa is None else kappa
    hat_lo = np.full(n, -np.inf) if hat_lo is None else hat_lo
    hat_peak = np.zeros(n) if hat_peak is None else hat_peak
    hat_hi = np.full(n, np.inf) if hat_hi is None else hat_hi
    P = np.ascontiguousarray(
        np.vstack([window_lo, window_hi, thresholds, weights, kappa, hat_lo, hat_peak, hat_hi]), dtype=float
    )
    if P.ndim != 2 or P.shape[0] != 8:
        raise InvalidParameterError(f"channel parameters: expected 8 rows of equal length, got shape {P.shape}")
    return P


def play_operator(
    u: np.ndarray, thresholds: np.ndarray, initial_state: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Play operators F_r[u] for many thresholds at once, with explicit state.

    .. math:: z_{i,k} = \\max(u_k - r_i, \\min(u_k + r_i, z_{i,k-1}))

    (Brokate & Sprekels 1996, ch. 2; Gu et al. 2012).

    Parameters
    ----------
    u : array_like, shape (n_samples,)
        Input signal (any unit).
    thresholds : array_like, shape (n_operators,)
        Thresholds r_i >= 0, in input units.
    initial_state : array_like, shape (n_operators,), optional
        Play outputs before the first sample. Default: the virgin state at rest at ``u[0]``
        (z_{i,-1} = u_0, so every operator starts with zero memory).

    Returns
    -------
    outputs : ndarray, shape (n_samples, n_operators)
        z_{i,k}, in input units.
    final_state : ndarray, shape (n_operators,)
        State after the last sample; pass it as ``initial_state`` to continue the signal.

    Examples
    --------
    >>> z, state = play_operator([0.0, 1.0, 2.0, 3.0, 2.0, 1.0, 0.0], [0.0, 1.0])
    >>> z[:, 1].tolist()
    [0.0, 0.0, 1.0, 2.0, 2.0, 2.0, 1.0]
    >>> state.tolist()
    [0.0, 1.0]
    """
    u_arr = _as_signal(u, "u")
    r = np.ascontiguousarray(thresholds, dtype=float).ravel()
    if r.size == 0 or not np.all(np.isfinite(r)) or np.any(r < 0):
        raise InvalidParameterError(f"thresholds: expected finite values >= 0, got {r.tolist()}")
    if initial_state is None:
        z = np.full(r.shape, u_arr[0] if u_arr.size else 0.0)
    else:
        z = np.array(initial_state, dtype=float).ravel()
        if z.shape != r.shape or not np.all(np.isfinite(z)):
            raise InvalidParameterError(
                f"initial_state: expected {r.size} finite values (one per threshold), got shape {z.shape}"
            )
    out = _play_matrix(u_arr, r, z)
    return out, z


def _as_signal(u: object, name: str) -> np.ndarray:
    arr = np.ascontiguousarray(u, dtype=float)
    if arr.ndim != 1:
        raise InvalidParameterError(f"{name}: expected a signal of shape (n_samples,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name}: contains non-finite values (NaN or inf)")
    return arr
