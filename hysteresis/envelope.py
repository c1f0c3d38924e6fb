"""Envelope functions of the generalized play operator (generalized Prandtl-Ishlinskii model).

A generalized play operator (Al Janaideh, Rakheja & Su, "Generalized Prandtl-Ishlinskii
hysteresis model: hysteresis modeling and its inverse for compensation in smart actuators",
IEEE CDC 2008; "An analytical generalized Prandtl-Ishlinskii model inversion for hysteresis
compensation in micropositioning control", IEEE/ASME Trans. Mechatronics 16(4), 2011) moves its
output along a loading curve :math:`\\gamma_l(u) - r` while the input rises and along an unloading
curve :math:`\\gamma_r(u) + r` while it falls, instead of :math:`u \\mp r`. The envelopes are
continuous and strictly increasing. Two forms are implemented:

* ``"tanh"`` (the form of the 2011 paper): :math:`\\gamma(u) = a_0 \\tanh(a_1 u + a_2) + a_3`
  with :math:`a_0 > 0, a_1 > 0`; its inverse is
  :math:`\\gamma^{-1}(v) = (\\operatorname{artanh}((v - a_3)/a_0) - a_2)/a_1` on
  :math:`(a_3 - a_0, a_3 + a_0)`;
* ``"affine"``: :math:`\\gamma(u) = c_1 u + c_0` with :math:`c_1 > 0` (with the same envelope on
  both branches the model is then the classical PI model).

The compiled kernels read an envelope as five numbers ``(a0, a1, a2, a3, a4)`` meaning
``a0 tanh(a1 u + a2) + a3`` when ``a0 != 0`` and ``a3 + a4 u`` when ``a0 == 0``
(:meth:`Envelope.packed`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InvalidParameterError

__all__ = ["Envelope"]

_FORMS = {"tanh": ("a0", "a1", "a2", "a3"), "affine": ("c1", "c0")}


@dataclass(frozen=True)
class Envelope:
    """A strictly increasing envelope function :math:`\\gamma`.

    Attributes
    ----------
    form : {'tanh', 'affine'}
        See the module docstring.
    coefficients : tuple of float
        ``(a0, a1, a2, a3)`` for 'tanh' (a0 > 0 and a3 in play units, a1 > 0 per input unit,
        a2 dimensionless), ``(c1, c0)`` for 'affine' (c1 > 0 play units per input unit).

    Examples
    --------
    >>> g = Envelope("tanh", (2.0, 0.5, 0.1, 1.0))
    >>> float(g.inverse(g(0.3)))  # doctest: +ELLIPSIS
    0.3000000000...
    >>> Envelope.identity()(1.5)
    1.5
    """

    form: str
    coefficients: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.form not in _FORMS:
            raise InvalidParameterError(f"envelope form: expected one of {sorted(_FORMS)}, got {self.form!r}")
        names = _FORMS[self.form]
        try:
            c = tuple(float(v) for v in self.coefficients)
        except (TypeError, ValueError) as exc:
            raise InvalidParameterError(f"envelope coefficients: expected {len(names)} numbers {names}, got {self.coefficients!r}") from exc
        if len(c) != len(names) or not all(math.isfinite(v) for v in c):
            raise InvalidParameterError(f"envelope coefficients ({self.form}): expected {len(names)} finite numbers {names}, got {list(c)}")
        if self.form == "tanh" and not (c[0] > 0 and c[1] > 0):
            raise InvalidParameterError(
                f"tanh envelope: expected a0 > 0 and a1 > 0 (strictly increasing), got a0 = {c[0]!r}, a1 = {c[1]!r}"
            )
        if self.form == "affine" and not c[0] > 0:
            raise InvalidParameterError(f"affine envelope: expected slope c1 > 0 (strictly increasing), got {c[0]!r}")
        object.__setattr__(self, "coefficients", c)

    @classmethod
    def identity(cls) -> Envelope:
        """:math:`\\gamma(u) = u` (the classical play)."""
        return cls("affine", (1.0, 0.0))

    def packed(self) -> np.ndarray:
        """The five numbers the kernels read, shape (5,)."""
        c = self.coefficients
        if self.form == "tanh":
            return np.array([c[0], c[1], c[2], c[3], 0.0])
        return np.array([0.0, 0.0, 0.0, c[1], c[0]])

    def __call__(self, u: float | np.ndarray) -> float | np.ndarray:
        """:math:`\\gamma(u)` (same operations as the compiled kernel)."""
        c = self.coefficients
        x = np.asarray(u, dtype=float)
        out = c[0] * np.tanh(c[1] * x + c[2]) + c[3] if self.form == "tanh" else c[1] + c[0] * x
        return out if np.ndim(u) else float(out)

    def derivative(self, u: float | np.ndarray) -> float | np.ndarray:
        """:math:`\\gamma'(u)` (> 0 everywhere)."""
        c = self.coefficients
        if self.form == "tanh":
            return c[0] * c[1] / np.cosh(c[1] * np.asarray(u, dtype=float) + c[2]) ** 2
        return np.full(np.shape(u), c[0]) if np.ndim(u) else c[0]

    def min_slope_on(self, lo: float, hi: float) -> float:
        """:math:`\\min_{u \\in [lo, hi]} \\gamma'(u)`: at an end of the interval (sech² is unimodal)."""
        return float(min(self.derivative(float(lo)), self.derivative(float(hi))))

    def inverse(self, v: float | np.ndarray) -> float | np.ndarray:
        """:math:`\\gamma^{-1}(v)`; NaN outside the range of a tanh envelope."""
        c = self.coefficients
        v_arr = np.asarray(v, dtype=float)
        if self.form == "tanh":
            with np.errstate(invalid="ignore", divide="ignore"):
                out = (np.arctanh((v_arr - c[3]) / c[0]) - c[2]) / c[1]
        else:
            out = (v_arr - c[1]) / c[0]
        return out if np.ndim(v) else float(out)

    def in_input_units(self, centre: float, scale: float) -> Envelope:
        """The envelope :math:`\\gamma((u - centre)/scale)` of the physical input u."""
        c = self.coefficients
        if self.form == "tanh":
            return Envelope("tanh", (c[0], c[1] / scale, c[2] - c[1] * centre / scale, c[3]))
        return Envelope("affine", (c[0] / scale, c[1] - c[0] * centre / scale))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"form": self.form, "coefficients": list(self.coefficients)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Envelope:
        """Inverse of :meth:`to_dict`; missing or unknown keys raise ``TypeError``."""
        return cls(**data)
