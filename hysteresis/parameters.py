"""Parameter sets of the Prandtl-Ishlinskii models (frozen dataclasses with tuples inside).

Two forward models share one evaluation scheme (see :mod:`hysteresis.play`):

* :class:`PIParameters`, the classical PI model (Kuhnen 2003; Gu et al., report ref. "Guo-Ying Gu, 2012"):

  .. math:: y = o + \\sum_{i=0}^{n-1} w_i F_{r_i}[u], \\qquad 0 = r_0 < r_1 < \\dots < r_{n-1},

  where :math:`w_0 F_{r_0}[u] = p_0 u` is the linear part.

* :class:`ModifiedPIParameters`, the asymmetric model of this package: a modified PI in the
  sense of Gu et al. (report ref. "Guo-Ying Gu, 2012": PI plus a monotone input function g(u)) whose operator
  density also depends on the input, so that it captures a loop whose width changes along the
  input (the rig's friction depends on the contact force) and an asymmetric up/down shape:

  .. math::

      y = o + g(u) - \\sum_{k=0}^{K-1} B_k(u) \\sum_{i=1}^{n} w_{k,i} E_{r_i}[u],
      \\qquad E_r[u] = u - F_r[u] \\in [-r, r],

  - g is continuous piecewise linear with slopes :math:`s_j` between breakpoints (Gu's
    polynomial g replaced by a monotone basis, so its slope is a linear constraint);
  - :math:`E_r` is the stop operator (Brokate & Sprekels 1996, ch. 2) and
    :math:`B_k` are piecewise-linear hats on the knots :math:`c_k` (a partition of unity:
    :math:`B_0 = 1` below :math:`c_0`, :math:`B_{K-1} = 1` above :math:`c_{K-1}`), so the
    weight of threshold r at input u is :math:`\\sum_k B_k(u) w_{k,i}`: the loop is as wide
    as the data say at each end. With K = 1 the model is Gu's modified PI.

  Strictly increasing next-step map. Given any state, the derivative of the output with
  respect to the next input is
  :math:`g'(u) - \\sum_i (\\omega_i'(u) E_i + \\omega_i(u) \\partial E_i/\\partial u)` with the
  density :math:`\\omega_i(u) = \\sum_k w_{k,i} B_k(u)`, :math:`|E_i| \\le r_i` and
  :math:`\\partial E_i/\\partial u \\in \\{0, 1\\}`, so with :math:`w_{k,i} \\ge 0` it is at least

  .. math:: m(u) = g'(u) - \\sum_i \\left(|\\omega_i'(u)|\\, r_i + \\omega_i(u)\\right).

  :meth:`ModifiedPIParameters.min_next_step_slope` computes :math:`\\min_u m(u)` exactly (m is
  piecewise linear between the union of breakpoints and knots); the fit constrains it to be at
  least ``min_slope`` > 0, and :meth:`~ModifiedPIParameters.check_invertible` refuses any
  parameter set where it is not positive. Then the model has an exact per-sample inverse
  (:class:`hysteresis.inverse.BracketingInverse`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from dhcvt.hysteresis import play as _k
from dhcvt.hysteresis.errors import InvalidParameterError, NotInvertibleError
from dhcvt.hysteresis.play import pack_channels

__all__ = ["PIParameters", "ModifiedPIParameters"]


def _float_tuple(name: str, values: object) -> tuple[float, ...]:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name}: expected a sequence of numbers, got {values!r}") from exc
    if arr.ndim != 1:
        raise InvalidParameterError(f"{name}: expected a flat sequence, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name}: expected finite values, got {arr.tolist()}")
    return tuple(float(v) for v in arr)


def _finite(name: str, value: object) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name}: expected a number, got {value!r}") from exc
    if not math.isfinite(v):
        raise InvalidParameterError(f"{name}: expected a finite number, got {value!r}")
    return v


@dataclass(frozen=True)
class PIParameters:
    """Classical Prandtl-Ishlinskii model :math:`y = o + \\sum_i w_i F_{r_i}[u]`.

    Attributes
    ----------
    thresholds : tuple of float, shape (n_operators,)
        :math:`0 = r_0 < r_1 < \\dots`, input units.
    weights : tuple of float, shape (n_operators,)
        :math:`w_i`, output units per input unit; :math:`w_0 = p_0` is the linear gain. Any
        finite values are accepted (an inverse PI has negative weights); see
        :meth:`check_invertible`.
    offset : float
        :math:`o`, output units.

    The model state is the tuple of play outputs :math:`z_i` (input units), shape
    ``(n_operators,)``; ``z_0`` is the last input.

    Examples
    --------
    >>> p = PIParameters(thresholds=(0.0, 1.0), weights=(1.0, 1.0))
    >>> p.inverse_parameters().weights
    (1.0, -0.5)
    """

    thresholds: tuple[float, ...]
    weights: tuple[float, ...]
    offset: float = 0.0

    model_type: ClassVar[str] = "prandtl-ishlinskii"

    def __post_init__(self) -> None:
        r = _float_tuple("thresholds", self.thresholds)
        w = _float_tuple("weights", self.weights)
        object.__setattr__(self, "thresholds", r)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "offset", _finite("offset", self.offset))
        if len(r) == 0:
            raise InvalidParameterError("thresholds: expected at least one threshold (r_0 = 0)")
        if len(w) != len(r):
            raise InvalidParameterError(f"weights: expected {len(r)} values (one per threshold), got {len(w)}")
        if r[0] != 0.0:
            raise InvalidParameterError(f"thresholds: expected r_0 = 0 (the linear term), got r_0 = {r[0]!r}")
        if any(b <= a for a, b in zip(r, r[1:], strict=False)):
            raise InvalidParameterError(f"thresholds: expected strictly increasing values, got {list(r)}")

    @property
    def n_operators(self) -> int:
        """Number of play operators, including the linear one (r_0 = 0)."""
        return len(self.thresholds)

    def channels(self) -> np.ndarray:
        """Kernel channel array, shape (8, n_operators): unbounded windows, no hats."""
        n = self.n_operators
        return pack_channels(np.full(n, -np.inf), np.full(n, np.inf), np.array(self.thresholds), np.array(self.weights))

    def virgin_state(self, u0: float) -> np.ndarray:
        """State at rest at input ``u0`` with no memory: :math:`z_i = u_0`."""
        return np.full(self.n_operators, float(u0))

    def evaluate(self, u: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Output for input ``u`` (shape (n_samples,)); ``state`` is advanced in place."""
        return _k._forward(np.ascontiguousarray(u, dtype=float), self.channels(), self.offset, state)

    def weight_sums(self) -> np.ndarray:
        """:math:`W_i = \\sum_{j \\le i} w_j` (the slopes of the initial loading curve)."""
        return np.cumsum(self.weights)

    def min_next_step_slope(self) -> float:
        """Smallest slope of the next-step map over all states: :math:`\\min_i W_i`."""
        return float(np.min(self.weight_sums()))

    def check_invertible(self) -> None:
        """Raise :class:`NotInvertibleError` unless every :math:`W_i > 0`.

        :math:`W_i > 0` for all i is necessary and sufficient for a strictly increasing
        initial loading curve, hence for the inverse PI to exist (Kuhnen 2003).
        """
        W = self.weight_sums()
        bad = np.flatnonzero(~(W > 0))
        if bad.size:
            i = int(bad[0])
            raise NotInvertibleError(
                f"PI model not invertible: weight sum W_{i} = sum(weights[:{i + 1}]) = {W[i]!r}; "
                "expected every W_i > 0 (w_0 > 0 and no weight prefix sum <= 0)"
            )

    def inverse_parameters(self) -> PIParameters:
        """Parameters of the analytic inverse, a PI model of the output.

        .. math::

            r'_i = \\sum_{j \\le i} w_j (r_i - r_j), \\quad
            w'_0 = 1/w_0, \\quad w'_i = 1/W_i - 1/W_{i-1}, \\quad o' = -o / W_{n-1}

        (Kuhnen 2003; Al Janaideh & Krejci 2013), so that
        :math:`u = o' + \\sum_i w'_i F_{r'_i}[y]`.
        """
        self.check_invertible()
        r = np.array(self.thresholds)
        w = np.array(self.weights)
        W = np.cumsum(w)
        r_inv = np.array([float(np.sum(w[: i + 1] * (r[i] - r[: i + 1]))) for i in range(r.size)])
        w_inv = np.empty_like(w)
        w_inv[0] = 1.0 / W[0]
        w_inv[1:] = 1.0 / W[1:] - 1.0 / W[:-1]
        return PIParameters(thresholds=tuple(r_inv), weights=tuple(w_inv), offset=-self.offset / W[-1])

    def inverse_state(self, state: np.ndarray) -> np.ndarray:
        """Inverse model's play states (output units) from forward states ``state``.

        :math:`z'_i = W_i z_i + \\sum_{j>i} w_j z_j + o` (Brokate & Sprekels 1996, sec. 2.5):
        the inverse PI of :meth:`inverse_parameters` driven by y continues from them.
        """
        z = np.asarray(state, dtype=float)
        w = np.array(self.weights)
        W = np.cumsum(w)
        after = np.concatenate([np.cumsum((w * z)[::-1])[::-1][1:], [0.0]])
        return W * z + after + self.offset

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (lists of floats)."""
        return {"thresholds": list(self.thresholds), "weights": list(self.weights), "offset": self.offset}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PIParameters:
        """Inverse of :meth:`to_dict`; missing or unknown keys raise ``TypeError``."""
        return cls(**data)


@dataclass(frozen=True)
class ModifiedPIParameters:
    """Asymmetric (modified) PI model; see the module docstring for the equation.

    Attributes
    ----------
    slope_breakpoints : tuple of float, shape (n_segments - 1,)
        Interior breakpoints of g, strictly increasing, input units.
    slopes : tuple of float, shape (n_segments,)
        Slopes :math:`s_j` of g on each segment (the first and last extend to -inf/+inf),
        output units per input unit.
    density_knots : tuple of float, shape (n_knots,)
        Knots :math:`c_k` of the hats :math:`B_k`, strictly increasing, input units.
    thresholds : tuple of float, shape (n_operators,)
        Stop thresholds :math:`r_i > 0`, strictly increasing, input units.
    weights : tuple of tuple of float, shape (n_knots, n_operators)
        :math:`w_{k,i} \\ge 0`, output units per input unit.
    offset : float
        Output units.

    The state is the array of all channel play outputs (input units), shape
    ``(n_segments + n_knots * n_operators,)``: first the g channels (the input clipped to
    each segment), then the plays :math:`F_{r_i}[u]` knot by knot.
    """

    slope_breakpoints: tuple[float, ...]
    slopes: tuple[float, ...]
    density_knots: tuple[float, ...]
    thresholds: tuple[float, ...]
    weights: tuple[tuple[float, ...], ...]
    offset: float = 0.0

    model_type: ClassVar[str] = "modified-prandtl-ishlinskii"

    def __post_init__(self) -> None:
        b = _float_tuple("slope_breakpoints", self.slope_breakpoints)
        s = _float_tuple("slopes", self.slopes)
        c = _float_tuple("density_knots", self.density_knots)
        r = _float_tuple("thresholds", self.thresholds)
        object.__setattr__(self, "slope_breakpoints", b)
        object.__setattr__(self, "slopes", s)
        object.__setattr__(self, "density_knots", c)
        object.__setattr__(self, "thresholds", r)
        object.__setattr__(self, "offset", _finite("offset", self.offset))
        if len(s) != len(b) + 1:
            raise InvalidParameterError(
                f"slopes: expected len(slope_breakpoints) + 1 = {len(b) + 1} values, got {len(s)}"
            )
        if any(y <= x for x, y in zip(b, b[1:], strict=False)):
            raise InvalidParameterError(f"slope_breakpoints: expected strictly increasing values, got {list(b)}")
        if len(c) == 0 or any(y <= x for x, y in zip(c, c[1:], strict=False)):
            raise InvalidParameterError(f"density_knots: expected >= 1 strictly increasing values, got {list(c)}")
        if len(r) == 0 or r[0] <= 0 or any(y <= x for x, y in zip(r, r[1:], strict=False)):
            raise InvalidParameterError(f"thresholds: expected >= 1 strictly increasing values > 0, got {list(r)}")
        if len(self.weights) != len(c):
            raise InvalidParameterError(f"weights: expected {len(c)} rows (one per density knot), got {len(self.weights)}")
        rows = []
        for k, row in enumerate(self.weights):
            rr = _float_tuple(f"weights[{k}]", row)
            if len(rr) != len(r):
                raise InvalidParameterError(f"weights[{k}]: expected {len(r)} values (one per threshold), got {len(rr)}")
            rows.append(rr)
        object.__setattr__(self, "weights", tuple(rows))

    @property
    def n_channels(self) -> int:
        """Length of the state vector."""
        return len(self.slopes) + len(self.density_knots) * len(self.thresholds)

    def _hats(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = np.array(self.density_knots)
        lo = np.concatenate([[-np.inf], c[:-1]])
        hi = np.concatenate([c[1:], [np.inf]])
        return lo, c, hi

    def channels(self) -> np.ndarray:
        """Kernel channel array, shape (8, n_channels)."""
        b = np.array(self.slope_breakpoints)
        G = len(self.slopes)
        K = len(self.density_knots)
        n = len(self.thresholds)
        h_lo, h_pk, h_hi = self._hats()
        return pack_channels(
            np.concatenate([[-np.inf], b, np.full(K * n, -np.inf)]),
            np.concatenate([b, [np.inf], np.full(K * n, np.inf)]),
            np.concatenate([np.zeros(G), np.tile(self.thresholds, K)]),
            np.concatenate([self.slopes, np.ravel(self.weights)]),
            np.concatenate([np.zeros(G), np.ones(K * n)]),
            np.concatenate([np.full(G, -np.inf), np.repeat(h_lo, n)]),
            np.concatenate([np.zeros(G), np.repeat(h_pk, n)]),
            np.concatenate([np.full(G, np.inf), np.repeat(h_hi, n)]),
        )

    def virgin_state(self, u0: float) -> np.ndarray:
        """State at rest at ``u0``: every play output equals its clipped input (all stops 0)."""
        P = self.channels()
        return np.clip(float(u0), P[0], P[1])

    def evaluate(self, u: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Output for input ``u`` (shape (n_samples,)); ``state`` is advanced in place."""
        return _k._gforward(np.ascontiguousarray(u, dtype=float), self.channels(), self.offset, state)

    def slope_bound_profile(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The lower bound m(u) of the next-step slope on each piece where it is linear.

        Returns ``(u_left, m_left, m_right)``: the pieces start at ``u_left`` (the first at
        -inf) and m takes ``m_left``/``m_right`` at the two ends of each piece (one-sided
        limits; on the unbounded end pieces m is constant).
        """
        pts = np.unique(np.concatenate([self.slope_breakpoints, self.density_knots]))
        edges = np.concatenate([[-np.inf], pts, [np.inf]])
        r = np.array(self.thresholds)
        w = np.array(self.weights)
        h_lo, h_pk, h_hi = self._hats()
        b = np.array(self.slope_breakpoints)
        slopes = np.array(self.slopes)
        lefts, m_l, m_r = [], [], []
        for a, e in zip(edges[:-1], edges[1:], strict=True):
            mid = 0.5 * (a + e) if np.isfinite(a) and np.isfinite(e) else (e - 1.0 if np.isfinite(e) else a + 1.0)
            g_slope = slopes[np.searchsorted(b, mid)]
            dBw = np.zeros(len(r))
            for k in range(len(self.density_knots)):
                dBw += w[k] * _hat_slope_np(mid, h_lo[k], h_pk[k], h_hi[k])
            ends = []
            for u in (a, e):
                u_eval = mid if not np.isfinite(u) else u
                Bw = np.zeros(len(r))
                for k in range(len(self.density_knots)):
                    Bw += w[k] * _hat_np(u_eval, h_lo[k], h_pk[k], h_hi[k])
                ends.append(g_slope - float(np.sum(np.abs(dBw) * r + Bw)))
            lefts.append(a)
            m_l.append(ends[0])
            m_r.append(ends[1])
        return np.array(lefts), np.array(m_l), np.array(m_r)

    def min_next_step_slope(self) -> float:
        """:math:`\\min_u m(u)`, the smallest possible slope of the next-step map over all
        states and inputs (valid when every weight is >= 0)."""
        _, m_l, m_r = self.slope_bound_profile()
        return float(min(m_l.min(), m_r.min()))

    def check_invertible(self) -> None:
        """Raise :class:`NotInvertibleError` unless the next-step map is strictly increasing
        by construction: every weight >= 0 and :math:`\\min_u m(u) > 0`."""
        for k, row in enumerate(self.weights):
            for i, w in enumerate(row):
                if w < 0:
                    raise NotInvertibleError(
                        f"modified PI not invertible: weights[{k}][{i}] = {w!r}; expected >= 0 "
                        "(a negative weight can make the next-step map decrease)"
                    )
        lefts, m_l, m_r = self.slope_bound_profile()
        j = int(np.argmin(np.minimum(m_l, m_r)))
        worst = float(min(m_l[j], m_r[j]))
        if not worst > 0:
            raise NotInvertibleError(
                f"modified PI not invertible: the next-step slope bound m(u) = g'(u) - sum_i (|omega_i'| r_i + omega_i) "
                f"reaches {worst!r} on the piece starting at u = {lefts[j]!r}; expected > 0 everywhere"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (lists of floats)."""
        return {
            "slope_breakpoints": list(self.slope_breakpoints),
            "slopes": list(self.slopes),
            "density_knots": list(self.density_knots),
            "thresholds": list(self.thresholds),
            "weights": [list(row) for row in self.weights],
            "offset": self.offset,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModifiedPIParameters:
        """Inverse of :meth:`to_dict`; missing or unknown keys raise ``TypeError``."""
        return cls(**data)


def _hat_np(u: float, a: float, p: float, b: float) -> float:
    if u <= p:
        if a == -np.inf:
            return 1.0
        return 0.0 if u <= a else (u - a) / (p - a)
    if b == np.inf:
        return 1.0
    return 0.0 if u >= b else (b - u) / (b - p)


def _hat_slope_np(u: float, a: float, p: float, b: float) -> float:
    """dB/du at an interior point u (not on a knot)."""
    if u < p:
        return 0.0 if (a == -np.inf or u <= a) else 1.0 / (p - a)
    return 0.0 if (b == np.inf or u >= b) else -1.0 / (b - p)


def as_state(params: Any, state: ArrayLike, name: str = "initial_state") -> np.ndarray:
    """Validated, owned copy of a state vector for ``params``."""
    n = params.n_operators if isinstance(params, PIParameters) else params.n_channels
    z = np.array(state, dtype=float).ravel()
    if z.shape != (n,) or not np.all(np.isfinite(z)):
        raise InvalidParameterError(f"{name}: expected {n} finite play outputs, got shape {z.shape}")
    return z
