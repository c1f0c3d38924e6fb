"""Parameters of the generalized Prandtl-Ishlinskii (GPI) model.

The generalized play operator with loading envelope :math:`\\gamma_l` and unloading envelope
:math:`\\gamma_r` (Al Janaideh, Rakheja & Su, IEEE/ASME Trans. Mechatronics 16(4), 2011, eq. of the
generalized play; envelopes in :mod:`hysteresis.envelope`) is, in discrete time,

.. math::

    S_r[u]_k = \\max\\bigl(\\gamma_l(u_k) - r,\\ \\min(\\gamma_r(u_k) + r,\\ S_r[u]_{k-1})\\bigr),

and the model is

.. math::

    y = o + w_0 \\bar\\gamma(u) + \\sum_{i=1}^{n-1} w_i S_{r_i}[u], \\qquad
    \\bar\\gamma = (\\gamma_l + \\gamma_r)/2, \\quad 0 = r_0 < r_1 < \\dots < r_{n-1}.

With :math:`\\gamma_l = \\gamma_r = \\gamma` (*symmetric* envelopes) :math:`S_r[u] = F_r[\\gamma(u)]`, so the
model is the classical PI model of :math:`\\gamma(u)`, :math:`\\bar\\gamma = \\gamma` is its r = 0 play,
and its inverse is analytic: :math:`u = \\gamma^{-1}(\\Pi^{-1}[y])` with the inverse PI
:math:`\\Pi^{-1}` (Kuhnen 2003) — the analytical inversion of the 2011 paper. With different
envelopes (asymmetric loops) no closed-form inverse is known and the inverse is the exact
per-sample bracketing one (:class:`hysteresis.inverse.BracketingInverse`).

The direct term :math:`w_0 \\bar\\gamma` is this package's choice for the r = 0 channel (the
r = 0 generalized play would itself be hysteretic when :math:`\\gamma_l \\ne \\gamma_r`): it makes the
next-step map strictly increasing whenever :math:`w_0 > 0` and :math:`w_i \\ge 0`, with slope at
least :math:`w_0 \\min \\bar\\gamma'`, since every play term is non-decreasing in the next input.

State: the channel outputs :math:`(\\bar\\gamma(u_{k}), S_{r_1}, \\dots)`, shape (n_operators,), in play
(envelope) units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from . import play as _k
from .envelope import Envelope
from .errors import InvalidParameterError, NotInvertibleError
from .parameters import PIParameters, _finite, _float_tuple
from .play import pack_channels

__all__ = ["GeneralizedPIParameters"]


@dataclass(frozen=True)
class GeneralizedPIParameters:
    """Generalized PI model; see the module docstring for the equation.

    Attributes
    ----------
    loading_envelope, unloading_envelope : Envelope
        :math:`\\gamma_l`, :math:`\\gamma_r` (input units -> play units).
    thresholds : tuple of float, shape (n_operators,)
        :math:`r_0 = 0 < r_1 < \\dots`, play units.
    weights : tuple of float, shape (n_operators,)
        :math:`w_i`, output units per play unit.
    offset : float
        Output units.

    Examples
    --------
    Symmetric tanh envelope: the model is the classical PI of :math:`\\gamma(u)`.

    >>> g = Envelope("tanh", (2.0, 0.5, 0.0, 0.0))
    >>> p = GeneralizedPIParameters(g, g, thresholds=(0.0, 0.2), weights=(1.0, 0.5))
    >>> u = np.array([0.0, 1.0, 0.5])
    >>> pi = PIParameters((0.0, 0.2), (1.0, 0.5))
    >>> bool(np.allclose(p.evaluate(u, p.virgin_state(0.0)), pi.evaluate(g(u), pi.virgin_state(0.0))))
    True
    """

    loading_envelope: Envelope
    unloading_envelope: Envelope
    thresholds: tuple[float, ...]
    weights: tuple[float, ...]
    offset: float = 0.0

    model_type: ClassVar[str] = "generalized-prandtl-ishlinskii"

    def __post_init__(self) -> None:
        for name in ("loading_envelope", "unloading_envelope"):
            env = getattr(self, name)
            if isinstance(env, dict):
                env = Envelope.from_dict(env)
                object.__setattr__(self, name, env)
            if not isinstance(env, Envelope):
                raise InvalidParameterError(f"{name}: expected an Envelope, got {type(env).__name__}")
        r = _float_tuple("thresholds", self.thresholds)
        w = _float_tuple("weights", self.weights)
        object.__setattr__(self, "thresholds", r)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "offset", _finite("offset", self.offset))
        if len(r) == 0 or r[0] != 0.0:
            raise InvalidParameterError(f"thresholds: expected r_0 = 0 (the direct term) first, got {list(r)}")
        if any(b <= a for a, b in zip(r, r[1:], strict=False)):
            raise InvalidParameterError(f"thresholds: expected strictly increasing values, got {list(r)}")
        if len(w) != len(r):
            raise InvalidParameterError(f"weights: expected {len(r)} values (one per threshold), got {len(w)}")

    @property
    def symmetric(self) -> bool:
        """True when :math:`\\gamma_l = \\gamma_r` (then the inverse is analytic)."""
        return self.loading_envelope == self.unloading_envelope

    @property
    def n_operators(self) -> int:
        """Number of channels including the direct term."""
        return len(self.thresholds)

    @property
    def n_channels(self) -> int:
        """Length of the state vector (= ``n_operators``)."""
        return len(self.thresholds)

    @property
    def n_free_parameters(self) -> int:
        """Weights, offset and envelope coefficients (the thresholds are a fixed grid)."""
        n_env = len(self.loading_envelope.coefficients) + (0 if self.symmetric else len(self.unloading_envelope.coefficients))
        return self.n_operators + 1 + n_env

    def channels(self) -> np.ndarray:
        """Kernel channel array, shape (8, n_operators): row 2 thresholds, row 3 weights."""
        n = self.n_operators
        return pack_channels(np.full(n, -np.inf), np.full(n, np.inf), np.array(self.thresholds), np.array(self.weights))

    def envelope_array(self) -> np.ndarray:
        """Packed envelopes read by the kernels, shape (10,): :math:`\\gamma_l` then :math:`\\gamma_r`."""
        return np.ascontiguousarray(np.concatenate([self.loading_envelope.packed(), self.unloading_envelope.packed()]))

    def virgin_state(self, u0: float) -> np.ndarray:
        """State at rest at ``u0`` with no memory: every play at the mean envelope
        :math:`\\bar\\gamma(u_0)`, limited to its band :math:`[\\gamma_l(u_0) - r, \\gamma_r(u_0) + r]`."""
        gl = float(self.loading_envelope(float(u0)))
        gr = float(self.unloading_envelope(float(u0)))
        m = 0.5 * (gl + gr)
        r = np.array(self.thresholds)
        z = np.maximum(gl - r, np.minimum(gr + r, m))
        z[0] = m
        return z

    def evaluate(self, u: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Output for input ``u`` (shape (n_samples,)); ``state`` is advanced in place."""
        return _k._gpi_forward(np.ascontiguousarray(u, dtype=float), self.channels(), self.envelope_array(), self.offset, state)

    def resting_output(self, u0: float) -> float:
        """Output of the virgin model at rest at ``u0``."""
        return self.offset + float(np.dot(self.weights, self.virgin_state(u0)))

    def resting_input(self, target: float, valid_input_range: tuple[float, float]) -> float:
        """Input u0 whose resting output is ``target``, clamped to the range (the resting
        output is strictly increasing: bisection to the last bit)."""
        lo, hi = (float(v) for v in valid_input_range)
        if self.symmetric:
            W = float(np.sum(self.weights))
            v = (float(target) - self.offset) / W
            g = self.loading_envelope
            v_lo, v_hi = float(g(lo)), float(g(hi))
            if v <= v_lo:
                return lo
            if v >= v_hi:
                return hi
            return min(max(float(g.inverse(v)), lo), hi)
        if target <= self.resting_output(lo):
            return lo
        if target >= self.resting_output(hi):
            return hi
        a, b = lo, hi
        for _ in range(200):
            c = 0.5 * (a + b)
            if not (a < c < b):
                break
            if self.resting_output(c) < target:
                a = c
            else:
                b = c
        return 0.5 * (a + b)

    def min_next_step_slope(self, valid_input_range: tuple[float, float]) -> float:
        """Lower bound of the next-step slope over all states on the range:
        :math:`w_0 \\min \\bar\\gamma'` (each play term is non-decreasing)."""
        lo, hi = valid_input_range
        m = 0.5 * (self.loading_envelope.min_slope_on(lo, hi) + self.unloading_envelope.min_slope_on(lo, hi))
        return self.weights[0] * m

    def check_invertible(self) -> None:
        """Raise :class:`NotInvertibleError` unless :math:`w_0 > 0` and every :math:`w_i \\ge 0`
        (with strictly increasing envelopes, which :class:`Envelope` guarantees, the next-step
        map is then strictly increasing)."""
        if not self.weights[0] > 0:
            raise NotInvertibleError(
                f"generalized PI not invertible: weights[0] = {self.weights[0]!r} (direct term); expected > 0"
            )
        for i, w in enumerate(self.weights[1:], start=1):
            if w < 0:
                raise NotInvertibleError(
                    f"generalized PI not invertible: weights[{i}] = {w!r}; expected >= 0 "
                    "(a negative play weight can make the next-step map decrease)"
                )

    def pi_part(self) -> PIParameters:
        """The classical PI model of :math:`\\gamma(u)` (symmetric envelopes only)."""
        if not self.symmetric:
            raise NotInvertibleError("generalized PI: the PI part exists only for symmetric envelopes (gamma_l = gamma_r)")
        return PIParameters(thresholds=self.thresholds, weights=self.weights, offset=self.offset)

    def inverse_parameters(self) -> PIParameters:
        """Inverse PI of :meth:`pi_part` (output -> play units); then :math:`u = \\gamma^{-1}(v)`.
        Raises :class:`NotInvertibleError` for asymmetric envelopes."""
        self.check_invertible()
        return self.pi_part().inverse_parameters()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "loading_envelope": self.loading_envelope.to_dict(),
            "unloading_envelope": self.unloading_envelope.to_dict(),
            "thresholds": list(self.thresholds),
            "weights": list(self.weights),
            "offset": self.offset,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GeneralizedPIParameters:
        """Inverse of :meth:`to_dict`; missing or unknown keys raise ``TypeError``."""
        d = dict(data)
        for key in ("loading_envelope", "unloading_envelope"):
            if key in d:
                if not isinstance(d[key], dict):
                    raise InvalidParameterError(f"{key}: expected an object {{'form': ..., 'coefficients': [...]}}, got {d[key]!r}")
                d[key] = Envelope.from_dict(d[key])
        return cls(**d)
