"""Parameters of the discrete Preisach model built from Krasnosel'skii-Pokrovskii kernels.

The Preisach model (Mayergoyz 1991; Brokate & Sprekels 1996, ch. 2.4) sums relays
:math:`R_{\\alpha\\beta}` (switch up at :math:`\\alpha`, down at :math:`\\beta \\le \\alpha`) over the
Preisach triangle with a density :math:`\\mu(\\alpha, \\beta) \\ge 0`. Here the triangle over the input
range :math:`[u_{lo}, u_{hi}]` is cut into N equal cells per axis (width :math:`\\Delta`), and each
relay of a cell pair (i, j), :math:`j \\le i`, is replaced by the Krasnosel'skii-Pokrovskii kernel
with linear ridges of width :math:`\\Delta` (Krasnosel'skii & Pokrovskii 1989; Banks, Kurdila & Webb,
"Identification of hysteretic control influence operators representing smart actuators",
Math. Probl. Eng. 3, 1997): rising, it goes from 0 to 1 while the input crosses cell i;
falling, from 1 to 0 while it crosses cell j. Such a kernel is exactly a play operator on the
input clipped to a window,

.. math::

    k_{ij}[u] = \\frac{F_{r_{ij}}[\\operatorname{clip}(u, e_j, e_{i+1})] - e_j - r_{ij}}{\\Delta},
    \\qquad r_{ij} = \\frac{e_i - e_j}{2},

with the cell edges :math:`e_k = u_{lo} + k\\Delta` — so the model runs on the package's
play-channel kernels (:mod:`hysteresis.play`), and the same compensator and C export. The model is

.. math::

    y = o + w_0 u + \\sum_{0 \\le j \\le i < N} w_{ij}\\, F_{r_{ij}}[\\operatorname{clip}(u, e_j, e_{i+1})],
    \\qquad \\mu_{ij} = w_{ij} \\Delta \\ge 0,

where :math:`\\mu_{ij}` (output units) is the discrete Preisach density: the output change when
kernel (i, j) switches fully; the diagonal cells (i = j, r = 0) are the reversible part. With
:math:`w_0 > 0` and every :math:`w_{ij} \\ge 0` each kernel is non-decreasing in the next input, so the
next-step map is strictly increasing (slope >= :math:`w_0`) and the exact bracketing inverse applies
on its monotone branches.

Limits: the state holds one value per kernel, :math:`N(N+1)/2 + 1` in all, and a step costs as
many play updates, so memory and time grow with the square of the grid resolution; details
narrower than one cell (:math:`\\Delta`) are smoothed; outside :math:`[u_{lo}, u_{hi}]` every kernel is
saturated and only the linear term moves. Like every Preisach model it has the wiping-out and
congruent-minor-loop properties (Mayergoyz's representation theorem): data without them
(e.g. loops whose shape depends on the past beyond the dominant extrema) are approximated, not
represented.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from . import play as _k
from .errors import InvalidParameterError, NotInvertibleError
from .parameters import _finite, _float_tuple
from .play import pack_channels

__all__ = ["KPParameters"]


@dataclass(frozen=True)
class KPParameters:
    """Discrete Preisach model of KP kernels; see the module docstring for the equation.

    Attributes
    ----------
    input_low, input_high : float
        The range covered by the Preisach triangle, input units (low < high).
    n_levels : int
        N, cells per axis (>= 1); there are N(N+1)/2 kernels.
    linear_weight : float
        :math:`w_0`, output units per input unit.
    weights : tuple of float, shape (N(N+1)/2,)
        :math:`w_{ij}` for i = 0..N-1, j = 0..i (row by row), output units per input unit.
    offset : float
        Output units.

    Examples
    --------
    One kernel (N = 1) is a ramp over the whole range: no hysteresis.

    >>> p = KPParameters(0.0, 1.0, 1, linear_weight=0.5, weights=(2.0,))
    >>> p.evaluate(np.array([0.0, 0.5, 1.0, 2.0]), p.virgin_state(0.0)).tolist()
    [0.0, 1.25, 2.5, 3.0]
    """

    input_low: float
    input_high: float
    n_levels: int
    linear_weight: float
    weights: tuple[float, ...]
    offset: float = 0.0

    model_type: ClassVar[str] = "krasnoselskii-pokrovskii"

    def __post_init__(self) -> None:
        lo = _finite("input_low", self.input_low)
        hi = _finite("input_high", self.input_high)
        if not lo < hi:
            raise InvalidParameterError(f"input_low, input_high: expected low < high, got ({lo!r}, {hi!r})")
        n = self.n_levels
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InvalidParameterError(f"n_levels: expected an integer >= 1, got {n!r}")
        w = _float_tuple("weights", self.weights)
        if len(w) != int(n) * (int(n) + 1) // 2:
            raise InvalidParameterError(f"weights: expected N(N+1)/2 = {int(n) * (int(n) + 1) // 2} values for n_levels = {n}, got {len(w)}")
        object.__setattr__(self, "input_low", lo)
        object.__setattr__(self, "input_high", hi)
        object.__setattr__(self, "n_levels", int(n))
        object.__setattr__(self, "linear_weight", _finite("linear_weight", self.linear_weight))
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "offset", _finite("offset", self.offset))

    @property
    def cell_width(self) -> float:
        """:math:`\\Delta`, input units."""
        return (self.input_high - self.input_low) / self.n_levels

    @property
    def edges(self) -> np.ndarray:
        """Cell edges :math:`e_0 = u_{lo}, \\dots, e_N = u_{hi}`, shape (N + 1,)."""
        k = np.arange(self.n_levels + 1)
        e = self.input_low + (self.input_high - self.input_low) * k / self.n_levels
        e[-1] = self.input_high
        return e

    @property
    def n_channels(self) -> int:
        """Length of the state vector: N(N+1)/2 kernels + the linear term."""
        return 1 + len(self.weights)

    @property
    def n_free_parameters(self) -> int:
        """Kernel weights, linear weight and offset."""
        return self.n_channels + 1

    def _cells(self) -> tuple[np.ndarray, np.ndarray]:
        i, j = np.tril_indices(self.n_levels)
        return i, j

    def channels(self) -> np.ndarray:
        """Kernel channel array, shape (8, n_channels): the linear term, then kernel (i, j)
        as the play of threshold :math:`(e_i - e_j)/2` on the input clipped to :math:`[e_j, e_{i+1}]`."""
        e = self.edges
        i, j = self._cells()
        return pack_channels(
            np.concatenate([[-np.inf], e[j]]),
            np.concatenate([[np.inf], e[i + 1]]),
            np.concatenate([[0.0], 0.5 * (e[i] - e[j])]),
            np.concatenate([[self.linear_weight], self.weights]),
        )

    def virgin_state(self, u0: float) -> np.ndarray:
        """State at rest at ``u0`` with no memory: each play at ``u0`` limited to
        :math:`[e_j + r_{ij}, e_{i+1} - r_{ij}]`, i.e. the relays of its cell with centre
        :math:`(\\alpha + \\beta)/2 < u_0` up and the others down — the Preisach counterpart of the
        classical PI's virgin state :math:`z_i = u_0` (the kernels of one threshold sum to that play)."""
        P = self.channels()
        return np.clip(float(u0), P[0] + P[2], P[1] - P[2])

    def evaluate(self, u: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Output for input ``u`` (shape (n_samples,)); ``state`` is advanced in place."""
        return _k._forward(np.ascontiguousarray(u, dtype=float), self.channels(), self.offset, state)

    def density(self) -> np.ndarray:
        """Discrete Preisach density :math:`\\mu_{ij} = w_{ij}\\Delta` (output units), shape (N, N),
        row i = switch-up cell (:math:`\\alpha`), column j = switch-down cell (:math:`\\beta`); zero above
        the diagonal."""
        out = np.zeros((self.n_levels, self.n_levels))
        i, j = self._cells()
        out[i, j] = np.array(self.weights) * self.cell_width
        return out

    def min_next_step_slope(self, valid_input_range: tuple[float, float] | None = None) -> float:
        """Lower bound of the next-step slope over all states: :math:`w_0`."""
        return self.linear_weight

    def check_invertible(self) -> None:
        """Raise :class:`NotInvertibleError` unless :math:`w_0 > 0` and every :math:`w_{ij} \\ge 0`."""
        if not self.linear_weight > 0:
            raise NotInvertibleError(f"KP Preisach model not invertible: linear_weight = {self.linear_weight!r}; expected > 0")
        bad = np.flatnonzero(np.array(self.weights) < 0)
        if bad.size:
            k = int(bad[0])
            raise NotInvertibleError(
                f"KP Preisach model not invertible: weights[{k}] = {self.weights[k]!r}; expected >= 0 (a Preisach density is non-negative)"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "input_low": self.input_low,
            "input_high": self.input_high,
            "n_levels": self.n_levels,
            "linear_weight": self.linear_weight,
            "weights": list(self.weights),
            "offset": self.offset,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> KPParameters:
        """Inverse of :meth:`to_dict`; missing or unknown keys raise ``TypeError``."""
        return cls(**data)
