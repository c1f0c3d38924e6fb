"""Parameter sets of the Prandtl-Ishlinskii models (frozen dataclasses with tuples inside).

Two forward models share one evaluation scheme (see :mod:`hysteresis.play`):

* :class:`PIParameters`, the classical PI model (Gu et al. 2012, eq. 1; Kuhnen 2003, eq. 2):

  .. math:: y = o + \\sum_{i=0}^{n-1} w_i F_{r_i}[u], \\qquad 0 = r_0 < r_1 < \\dots < r_{n-1},

  where :math:`w_0 F_{r_0}[u] = p_0 u` is the linear part.

* :class:`ModifiedPIParameters`, the asymmetric model of this package: a modified PI in the
  sense of Gu et al. 2012 (eq. 5: PI plus a monotone input function g(u)), with two changes
  so that it captures a loop whose width varies along the input (the rig's friction depends on
  the contact force) and so that monotonicity holds by construction:

  .. math:: y = o + g(u) + \\sum_{k=0}^{K-1} \\sum_{i} w_{k,i}\\, F_{r_{k,i}}[\\phi_k(u)],

  - g is continuous piecewise linear with slopes :math:`s_j > 0` between the breakpoints
    (Gu's polynomial g replaced by a monotone basis, so g' > 0 is a linear constraint);
  - :math:`\\phi_k(u) = \\min(\\max(u, c_{k-1}), c_{k+1})` clips the input to the window
    around centre :math:`c_k` (the first and last windows are open to -inf/+inf); plays on
    overlapping windows carry their own weights, so the loop width can change along the input
    and differ between the rising and falling branch.

  With :math:`s_j > 0` and :math:`w_{k,i} \\ge 0` every term of the next-step map is
  non-decreasing in the next input and g is strictly increasing, so the next-step map is
  strictly increasing with slope at least :math:`\\min_j s_j`: the model has an exact
  per-sample inverse (:class:`hysteresis.inverse.BracketingInverse`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from hysteresis.errors import InvalidParameterError, NotInvertibleError
from hysteresis.play import pack_channels

__all__ = ["PIParameters", "ModifiedPIParameters", "parameters_from_dict"]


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
        if any(b <= a for a, b in zip(r, r[1:])):
            raise InvalidParameterError(f"thresholds: expected strictly increasing values, got {list(r)}")

    @property
    def n_operators(self) -> int:
        """Number of play operators, including the linear one (r_0 = 0)."""
        return len(self.thresholds)

    def channels(self) -> np.ndarray:
        """Kernel channel array, shape (4, n_operators): unbounded windows."""
        n = self.n_operators
        return pack_channels(np.full(n, -np.inf), np.full(n, np.inf), np.array(self.thresholds), np.array(self.weights))

    def virgin_state(self, u0: float) -> np.ndarray:
        """State at rest at input ``u0`` with no memory: :math:`z_i = u_0`."""
        return np.full(self.n_operators, float(u0))

    def weight_sums(self) -> np.ndarray:
        """:math:`W_i = \\sum_{j \\le i} w_j` (the slopes of the initial loading curve)."""
        return np.cumsum(self.weights)

    def min_next_step_slope(self) -> float:
        """Smallest slope of the next-step map over all states: :math:`\\min_i W_i`."""
        return float(np.min(self.weight_sums()))

    def check_invertible(self) -> None:
        """Raise :class:`NotInvertibleError` unless every :math:`W_i > 0`.

        :math:`W_i > 0` for all i is necessary and sufficient for a strictly increasing
        initial loading curve, hence for the inverse PI to exist (Kuhnen 2003, sec. III).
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

        (Kuhnen 2003, eqs. 9-10; Al Janaideh & Krejci 2013, eq. 13), so that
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
    window_centres : tuple of float, shape (n_windows,)
        Centres :math:`c_k`, strictly increasing, input units. Window k spans
        :math:`[c_{k-1}, c_{k+1}]`; the first and last are open at their outer end.
    thresholds : tuple of tuple of float, shape (n_windows, n_operators)
        Thresholds :math:`r_{k,i} > 0`, input units.
    weights : tuple of tuple of float, shape (n_windows, n_operators)
        Weights :math:`w_{k,i}`, output units per input unit.
    offset : float
        Output units.

    The state is the array of all channel outputs (shape ``(n_segments + n_windows *
    n_operators,)``, input units): first the g channels (clipped input), then the plays by
    window.
    """

    slope_breakpoints: tuple[float, ...]
    slopes: tuple[float, ...]
    window_centres: tuple[float, ...]
    thresholds: tuple[tuple[float, ...], ...]
    weights: tuple[tuple[float, ...], ...]
    offset: float = 0.0

    model_type: ClassVar[str] = "modified-prandtl-ishlinskii"

    def __post_init__(self) -> None:
        b = _float_tuple("slope_breakpoints", self.slope_breakpoints)
        s = _float_tuple("slopes", self.slopes)
        c = _float_tuple("window_centres", self.window_centres)
        object.__setattr__(self, "slope_breakpoints", b)
        object.__setattr__(self, "slopes", s)
        object.__setattr__(self, "window_centres", c)
        object.__setattr__(self, "offset", _finite("offset", self.offset))
        if len(s) != len(b) + 1:
            raise InvalidParameterError(
                f"slopes: expected len(slope_breakpoints) + 1 = {len(b) + 1} values, got {len(s)}"
            )
        if any(y <= x for x, y in zip(b, b[1:])):
            raise InvalidParameterError(f"slope_breakpoints: expected strictly increasing values, got {list(b)}")
        if len(c) == 0 or any(y <= x for x, y in zip(c, c[1:])):
            raise InvalidParameterError(f"window_centres: expected >= 1 strictly increasing values, got {list(c)}")
        rows_r, rows_w = [], []
        for name, rows, out in (("thresholds", self.thresholds, rows_r), ("weights", self.weights, rows_w)):
            if len(rows) != len(c):
                raise InvalidParameterError(f"{name}: expected {len(c)} rows (one per window), got {len(rows)}")
            for k, row in enumerate(rows):
                out.append(_float_tuple(f"{name}[{k}]", row))
        for k, (rr, ww) in enumerate(zip(rows_r, rows_w)):
            if len(rr) != len(ww):
                raise InvalidParameterError(f"weights[{k}]: expected {len(rr)} values (one per threshold), got {len(ww)}")
            if any(v <= 0 for v in rr):
                raise InvalidParameterError(f"thresholds[{k}]: expected values > 0, got {list(rr)}")
        object.__setattr__(self, "thresholds", tuple(rows_r))
        object.__setattr__(self, "weights", tuple(rows_w))

    @property
    def n_channels(self) -> int:
        """Length of the state vector."""
        return len(self.slopes) + sum(len(row) for row in self.thresholds)

    def _windows(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.array(self.window_centres)
        lo = np.concatenate([[-np.inf], c[:-1]])
        hi = np.concatenate([c[1:], [np.inf]])
        return lo, hi

    def channels(self) -> np.ndarray:
        """Kernel channel array, shape (4, n_channels)."""
        b = np.array(self.slope_breakpoints)
        lo = [np.concatenate([[-np.inf], b])]
        hi = [np.concatenate([b, [np.inf]])]
        r = [np.zeros(len(self.slopes))]
        w = [np.array(self.slopes)]
        wlo, whi = self._windows()
        for k, (rr, ww) in enumerate(zip(self.thresholds, self.weights)):
            lo.append(np.full(len(rr), wlo[k]))
            hi.append(np.full(len(rr), whi[k]))
            r.append(np.array(rr))
            w.append(np.array(ww))
        return pack_channels(np.concatenate(lo), np.concatenate(hi), np.concatenate(r), np.concatenate(w))

    def virgin_state(self, u0: float) -> np.ndarray:
        """State at rest at ``u0``: every channel output equals its clipped input."""
        P = self.channels()
        return np.clip(float(u0), P[0], P[1])

    def min_next_step_slope(self) -> float:
        """Lower bound of the next-step map's slope over all states (min of g's slopes),
        valid when all play weights are >= 0."""
        return float(min(self.slopes))

    def check_invertible(self) -> None:
        """Raise :class:`NotInvertibleError` unless the next-step map is strictly increasing
        by construction: every slope > 0 and every play weight >= 0."""
        for j, s in enumerate(self.slopes):
            if not s > 0:
                raise NotInvertibleError(f"modified PI not invertible: slopes[{j}] = {s!r}; expected > 0")
        for k, row in enumerate(self.weights):
            for i, w in enumerate(row):
                if w < 0:
                    raise NotInvertibleError(
                        f"modified PI not invertible: weights[{k}][{i}] = {w!r}; expected >= 0 "
                        "(a negative play weight can make the next-step map decrease)"
                    )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (lists of floats)."""
        return {
            "slope_breakpoints": list(self.slope_breakpoints),
            "slopes": list(self.slopes),
            "window_centres": list(self.window_centres),
            "thresholds": [list(row) for row in self.thresholds],
            "weights": [list(row) for row in self.weights],
            "offset": self.offset,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModifiedPIParameters:
        """Inverse of :meth:`to_dict`; missing or unknown keys raise ``TypeError``."""
        return cls(**data)


_TYPES: dict[str, type] = {
    PIParameters.model_type: PIParameters,
    ModifiedPIParameters.model_type: ModifiedPIParameters,
}


def parameters_from_dict(model_type: str, data: dict[str, Any]) -> PIParameters | ModifiedPIParameters:
    """Build the parameter object of ``model_type`` (``"prandtl-ishlinskii"`` or
    ``"modified-prandtl-ishlinskii"``) from its :meth:`to_dict` form."""
    try:
        cls = _TYPES[model_type]
    except KeyError:
        raise InvalidParameterError(f"model type {model_type!r} unknown; expected one of {sorted(_TYPES)}") from None
    return cls.from_dict(data)


def as_state(params: PIParameters | ModifiedPIParameters, state: Sequence[float] | np.ndarray, name: str = "initial_state") -> np.ndarray:
    """Validated, owned copy of a state vector for ``params``."""
    n = params.n_operators if isinstance(params, PIParameters) else params.n_channels
    z = np.array(state, dtype=float).ravel()
    if z.shape != (n,) or not np.all(np.isfinite(z)):
        raise InvalidParameterError(f"{name}: expected {n} finite play outputs, got shape {z.shape}")
    return z
