"""Hysteresis laws written for the tests, independent of the models fitted and of the simulator.

Both are rate independent and start virgin (at rest, no memory) at their first input:

* :func:`bouc_wen`: the Bouc-Wen law with exponent n = 1 written in the input instead of time
  (Ismail, Ikhouane & Rodellar, "The hysteresis Bouc-Wen model, a survey", Arch. Comput.
  Methods Eng. 16, 2009, eq. 3): :math:`dz = (A - (\\beta\\,\\mathrm{sgn}(du\\,z) + \\gamma)|z|)\\,du`,
  :math:`y = \\alpha k u + (1 - \\alpha) k z + c (e^{u} - 1)`; it does not obey the Masing
  rules (its loops at two amplitudes are not scaled copies), so no play-operator family
  represents it exactly;
* :func:`bouc_wen_read_backwards`: the same law driven by a displacement ``x`` and read from
  its output ``f`` to ``x`` (the position a Bouc-Wen force law reaches for a given force):
  wide loops whose slope is low after a reversal and grows, like a backlash;
* :func:`backlash_smooth`: a backlash of half-gap ``gap`` (a play) followed by a smooth
  saturating element ``up`` or ``down`` times tanh on the two sides (asymmetric).

With the default parameters :func:`bouc_wen` read forwards has thin loops (its memory term
saturates far beyond the inputs used) around a curved static part: nearly a static law.
"""

from __future__ import annotations

import math

import numpy as np


def bouc_wen(
    u: np.ndarray, *, A: float = 1.0, beta: float = 0.15, gamma: float = 0.05, alpha: float = 0.5, k: float = 1.0,
    exp_share: float = 0.0, substeps: int = 20,
) -> np.ndarray:
    """Rate-independent Bouc-Wen law (module docstring), integrated with ``substeps`` Euler
    steps per input sample."""
    u = np.asarray(u, dtype=float)
    y = np.empty_like(u)
    z = 0.0
    prev = float(u[0])
    for i, v in enumerate(u.tolist()):
        du = (v - prev) / substeps
        for _ in range(substeps):
            z += (A - (beta * np.sign(du * z) + gamma) * abs(z)) * du
        prev = v
        y[i] = alpha * k * v + (1.0 - alpha) * k * z + exp_share * np.expm1(v)
    return y


def bouc_wen_read_backwards(x: np.ndarray, *, exp_share: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(input, output) = (Bouc-Wen output for displacement ``x``, ``x``) with wide loops:
    beta = 0.5, gamma = 0.1, alpha = 0.3 and ``exp_share`` of an exponential static part."""
    x = np.asarray(x, dtype=float)
    return bouc_wen(x, beta=0.5, gamma=0.1, alpha=0.3, exp_share=exp_share), x


def backlash_smooth(
    u: np.ndarray, *, gap: float = 0.1, up: float = 1.0, down: float = 1.0, scale: float = 0.8
) -> np.ndarray:
    """Backlash (play of half-gap ``gap``, starting centred on the first input) followed by
    ``up * tanh(b / scale)`` for b > 0 and ``down * tanh(b / scale)`` for b <= 0."""
    u = np.asarray(u, dtype=float)
    z = float(u[0])
    b = np.empty_like(u)
    for i, v in enumerate(u.tolist()):
        z = max(v - gap, min(v + gap, z))
        b[i] = z
    return np.where(b > 0, up * np.tanh(b / scale), down * np.tanh(b / scale))


def cycles(amplitude: float, n_cycles: int = 2, n_per_cycle: int = 200, centre: float = 0.0) -> np.ndarray:
    """From rest at ``centre``: ``n_cycles`` sine cycles of ``amplitude`` about it."""
    t = np.linspace(0.0, n_cycles, n_cycles * n_per_cycle + 1)
    return centre + amplitude * np.sin(2.0 * np.pi * t)


def _play(u: np.ndarray, r: float) -> np.ndarray:
    """Play (backlash) of half-width ``r``, starting centred on the first input."""
    z = float(u[0])
    out = np.empty_like(u)
    for i, v in enumerate(u.tolist()):
        z = max(v - r, min(v + r, z))
        out[i] = z
    return out


def iwan(u: np.ndarray, *, linear: float = 0.25, yield_scale: float = 0.35, n_elements: int = 200,
         exp_share: float = 0.0) -> np.ndarray:
    """Iwan's distributed-element law: a spring in parallel with Jenkins elements (spring and
    Coulomb slider) whose yield displacements r are spread by the density
    :math:`\\varphi(r) = e^{-r/\\rho}/\\rho`, plus ``exp_share`` of a static exponential part:
    :math:`y = k u + \\int_0^\\infty \\varphi(r)\\, P_r[u]\\, dr + c\\,(e^u - 1)` (Iwan,
    "A distributed-element model for hysteresis and its steady-state dynamic response",
    J. Appl. Mech. 33, 1966; obeys the Masing rules when c = 0). The integral is taken by
    the midpoint rule on ``n_elements`` equal-probability yield displacements."""
    u = np.asarray(u, dtype=float)
    p = (np.arange(n_elements) + 0.5) / n_elements
    r = -yield_scale * np.log1p(-p)  # quantiles of the exponential density
    y = linear * u + exp_share * np.expm1(u)
    for rj in r.tolist():
        y = y + _play(u, rj) / n_elements
    return y


def duhem_backlash(u: np.ndarray, *, gap: float = 0.05, alpha: float = 4.0, slope: float = 0.6, g: float = 0.25,
                   exp_share: float = 0.3, substeps: int = 20) -> np.ndarray:
    """A backlash of half-gap ``gap`` (b = P_gap[u]) driving the Coleman-Hodgdon (Duhem) law
    :math:`dy = \\alpha\\,|db|\\,(f(b) - y) + g\\, db` with the asymmetric anhysteretic curve
    :math:`f(b) = s\\,b + c\\,(e^b - 1)` (Coleman & Hodgdon, "A constitutive relation for
    rate-independent hysteresis in ferromagnetically soft materials", Int. J. Eng. Sci. 24,
    1986); integrated with ``substeps`` Euler steps per sample, from y = f(b) at the first input."""
    u = np.asarray(u, dtype=float)
    b = _play(u, gap)
    y = np.empty_like(u)
    prev = float(b[0])
    v = slope * prev + exp_share * math.expm1(prev)
    for i, bi in enumerate(b.tolist()):
        db = (bi - prev) / substeps
        x = prev
        for _ in range(substeps):
            x += db
            v += alpha * abs(db) * (slope * x + exp_share * math.expm1(x) - v) + g * db
        prev = bi
        y[i] = v
    return y
