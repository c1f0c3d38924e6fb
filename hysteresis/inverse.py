"""Inverses of the PI models and the streaming compensator.

* :class:`InversePrandtlIshlinskii`: the analytic inverse of a classical PI model (itself a PI
  model of the output, Kuhnen 2003).
* :class:`InverseGeneralizedPI`: the analytic inverse of a generalized PI model with
  symmetric envelopes, :math:`u = \\gamma^{-1}(\\Pi^{-1}[y])` (Al Janaideh, Rakheja & Su 2011).
* :class:`BracketingInverse`: the exact per-sample inverse of any model of this package whose
  next-step map is strictly increasing (modified PI, generalized PI with asymmetric envelopes,
  KP Preisach model, and the classical PI too): at each
  sample solve ``model(u_next | state) = target`` for ``u_next`` by bracketing on the valid
  input range, to an absolute output tolerance.
* :class:`Compensator`: the thin stateful runner for a control loop, ``step(target) ->
  command``, ``reset(...)``, ``clamped``, ``apply(targets)``.

Both inverse objects are immutable and also offer the explicit-state form
``step(target, state) -> (command, state)``. Their state is the *forward* model's state (the
play outputs of the plant model, input units): the compensator tracks what it believes the
plant's hysteresis state is, so it can be reset to a known input position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike

from dhcvt.hysteresis import play as _k
from dhcvt.hysteresis.errors import InvalidParameterError, NotInvertibleError
from dhcvt.hysteresis.parameters import ModifiedPIParameters, PIParameters, as_state
from dhcvt.hysteresis.play import _as_signal

from .generalized_parameters import GeneralizedPIParameters
from .preisach_parameters import KPParameters

__all__ = [
    "InversePrandtlIshlinskii",
    "InverseGeneralizedPI",
    "BracketingInverse",
    "Compensator",
    "InverseModel",
    "resting_input",
]

_NO_ENVELOPE = np.zeros(0)

DEFAULT_RELATIVE_TOLERANCE = 1e-12


def _check_range(valid_input_range: tuple[float, float]) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in valid_input_range)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(
            f"valid_input_range: expected (low, high) in input units, got {valid_input_range!r}"
        ) from exc
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InvalidParameterError(f"valid_input_range: expected finite low < high, got ({lo!r}, {hi!r})")
    return lo, hi


@dataclass(frozen=True)
class InversePrandtlIshlinskii:
    """Analytic inverse of a classical PI model, clamped to a valid input range.

    Attributes
    ----------
    forward : PIParameters
        The forward model :math:`y = H[u]`.
    parameters : PIParameters
        The inverse :math:`u = H^{-1}[y]` (thresholds r'_i in output units, weights w'_i).
    valid_input_range : tuple of float
        (low, high) input units; commands outside are clamped.

    Examples
    --------
    Worked example (STYLE.md; Kuhnen 2003): thresholds (0, 1), weights (1, 1).

    >>> inv = InversePrandtlIshlinskii.from_forward(PIParameters((0.0, 1.0), (1.0, 1.0)), (-10.0, 10.0))
    >>> inv.parameters.weights
    (1.0, -0.5)
    >>> inv.predict([0.0, 1.0, 3.0, 5.0, 4.0, 3.0, 1.0], initial_state=[0.0, 0.0]).tolist()
    [0.0, 1.0, 2.0, 3.0, 2.0, 1.0, 0.0]
    """

    forward: PIParameters
    parameters: PIParameters
    valid_input_range: tuple[float, float]
    _Q: np.ndarray = field(init=False, repr=False, compare=False)

    kind = "analytic"

    def __post_init__(self) -> None:
        object.__setattr__(self, "valid_input_range", _check_range(self.valid_input_range))
        self.forward.check_invertible()
        Q = np.ascontiguousarray(
            np.vstack([self.forward.thresholds, self.forward.weights, self.parameters.thresholds, self.parameters.weights]),
            dtype=float,
        )
        Q.setflags(write=False)
        object.__setattr__(self, "_Q", Q)

    @classmethod
    def from_forward(cls, forward: PIParameters, valid_input_range: tuple[float, float]) -> InversePrandtlIshlinskii:
        """Build from the forward parameters (raises ``NotInvertibleError`` if no inverse)."""
        return cls(forward=forward, parameters=forward.inverse_parameters(), valid_input_range=valid_input_range)

    def _initial(self, initial_state: ArrayLike | None, targets: np.ndarray) -> np.ndarray:
        if initial_state is None:
            return self.forward.virgin_state(resting_input(self.forward, float(targets[0]), self.valid_input_range))
        return as_state(self.forward, initial_state)

    def predict(self, targets: np.ndarray, initial_state: np.ndarray | None = None) -> np.ndarray:
        """Commands u for output targets y, shape (n_samples,).

        Parameters
        ----------
        targets : array_like, shape (n_samples,)
            Desired outputs, output units.
        initial_state : array_like, shape (n_operators,), optional
            Forward model state before the first sample (input units). Default: virgin plant
            at rest at the input whose resting output is ``targets[0]``
            (:func:`resting_input`).
        """
        y = _as_signal(targets, "targets")
        z = self._initial(initial_state, y)
        clamped = np.zeros(y.size, dtype=np.bool_)
        lo, hi = self.valid_input_range
        return _k._analytic_apply(y, self._Q, self.forward.offset, z, lo, hi, clamped)

    def step(self, target: float, state: np.ndarray) -> tuple[float, np.ndarray, bool]:
        """Pure step: ``(command, new_state, clamped)``; ``state`` is not modified."""
        z = as_state(self.forward, state, "state")
        flag = np.zeros(1 + self._Q.shape[1])
        lo, hi = self.valid_input_range
        u = _k._analytic_step(float(target), self._Q, self.forward.offset, z, lo, hi, flag)
        return float(u), z, bool(flag[0])

    def compensator(self, initial_input: float | None = None) -> Compensator:
        """A streaming :class:`Compensator` starting virgin at ``initial_input`` (default: the
        middle of the valid input range)."""
        return Compensator(self, initial_input=initial_input)


@dataclass(frozen=True)
class InverseGeneralizedPI:
    """Analytic inverse of a generalized PI model with symmetric envelopes.

    The forward model is :math:`y = \\Pi[\\gamma(u)]` (a classical PI :math:`\\Pi` of the envelope),
    so :math:`u = \\gamma^{-1}(\\Pi^{-1}[y])` (Al Janaideh, Rakheja & Su, IEEE/ASME Trans.
    Mechatronics 16(4), 2011): the inverse PI runs from the forward play states (Kuhnen 2003),
    its output v is clamped to :math:`[\\gamma(u_{lo}), \\gamma(u_{hi})]` (the valid input range mapped
    through the increasing envelope), and :math:`\\gamma^{-1}` is closed form
    (:class:`hysteresis.envelope.Envelope`).

    Attributes
    ----------
    forward : GeneralizedPIParameters
        Symmetric envelopes (``forward.symmetric``).
    parameters : PIParameters
        The inverse PI :math:`\\Pi^{-1}` (output units -> play units).
    valid_input_range : tuple of float
        (low, high) input units; commands outside are clamped.
    """

    forward: GeneralizedPIParameters
    parameters: PIParameters
    valid_input_range: tuple[float, float]
    _Q: np.ndarray = field(init=False, repr=False, compare=False)
    _E: np.ndarray = field(init=False, repr=False, compare=False)
    _v_range: tuple[float, float] = field(init=False, repr=False, compare=False)

    kind = "analytic"

    def __post_init__(self) -> None:
        object.__setattr__(self, "valid_input_range", _check_range(self.valid_input_range))
        if not self.forward.symmetric:
            raise NotInvertibleError(
                "generalized PI with different loading and unloading envelopes has no analytic inverse; "
                "use BracketingInverse"
            )
        self.forward.check_invertible()
        Q = np.ascontiguousarray(
            np.vstack([self.forward.thresholds, self.forward.weights, self.parameters.thresholds, self.parameters.weights]),
            dtype=float,
        )
        Q.setflags(write=False)
        object.__setattr__(self, "_Q", Q)
        E = self.forward.envelope_array()
        E.setflags(write=False)
        object.__setattr__(self, "_E", E)
        lo, hi = self.valid_input_range
        # the envelope at the range ends, by the kernel's own arithmetic
        ends = _k._gpi_channel_matrix(np.array([lo, hi]), self.forward.channels()[:, :1].copy(), E, np.zeros(1))[:, 0]
        object.__setattr__(self, "_v_range", (float(ends[0]), float(ends[1])))

    @classmethod
    def from_forward(cls, forward: GeneralizedPIParameters, valid_input_range: tuple[float, float]) -> InverseGeneralizedPI:
        """Build from the forward parameters (raises ``NotInvertibleError`` if no analytic inverse)."""
        return cls(forward=forward, parameters=forward.inverse_parameters(), valid_input_range=valid_input_range)

    def _initial(self, initial_state: ArrayLike | None, targets: np.ndarray) -> np.ndarray:
        if initial_state is None:
            return self.forward.virgin_state(resting_input(self.forward, float(targets[0]), self.valid_input_range))
        return as_state(self.forward, initial_state)

    def predict(self, targets: np.ndarray, initial_state: np.ndarray | None = None) -> np.ndarray:
        """Commands u for output targets y, shape (n_samples,); arguments as
        :meth:`InversePrandtlIshlinskii.predict` (the state is the forward model's, play units)."""
        y = _as_signal(targets, "targets")
        z = self._initial(initial_state, y)
        clamped = np.zeros(y.size, dtype=np.bool_)
        lo, hi = self.valid_input_range
        v_lo, v_hi = self._v_range
        return _k._gpi_analytic_apply(y, self._Q, self._E, self.forward.offset, z, lo, hi, v_lo, v_hi, clamped)

    def step(self, target: float, state: np.ndarray) -> tuple[float, np.ndarray, bool]:
        """Pure step: ``(command, new_state, clamped)``; ``state`` is not modified."""
        z = as_state(self.forward, state, "state")
        flag = np.zeros(1 + self._Q.shape[1])
        lo, hi = self.valid_input_range
        v_lo, v_hi = self._v_range
        u = _k._gpi_analytic_step(float(target), self._Q, self._E, self.forward.offset, z, lo, hi, v_lo, v_hi, flag)
        return float(u), z, bool(flag[0])

    def compensator(self, initial_input: float | None = None) -> Compensator:
        """A streaming :class:`Compensator` starting virgin at ``initial_input``."""
        return Compensator(self, initial_input=initial_input)


def resting_input(forward: Any, target: float, valid_input_range: tuple[float, float]) -> float:
    """Input u0 at which a virgin plant at rest outputs ``target``, clamped to the range.

    At rest every channel output equals its input clipped to :math:`[\\ell_c + r_c, h_c - r_c]`,
    so the resting curve :math:`R(u) = o + \\sum_c w_c \\min(\\max(u, \\ell_c + r_c), h_c - r_c)` is piecewise linear and
    increasing (for an invertible model); it is inverted exactly by interpolation between its
    breakpoints. For the classical PI, :math:`u_0 = (y^* - o) / W_{n-1}`. A generalized PI
    model answers itself (:meth:`GeneralizedPIParameters.resting_input`).
    """
    if isinstance(forward, GeneralizedPIParameters):
        return forward.resting_input(float(target), valid_input_range)
    lo, hi = valid_input_range
    P = forward.channels()
    # at rest a play sits at its input, within [window low + r, window high - r] (a windowed
    # play of the KP Preisach model; the other models have r = 0 or infinite windows there)
    rest_lo, rest_hi = P[0] + P[2], P[1] - P[2]
    knots = np.concatenate([[lo, hi], rest_lo[np.isfinite(rest_lo)], rest_hi[np.isfinite(rest_hi)]])
    knots = np.unique(knots[(knots >= lo) & (knots <= hi)])
    values = forward.offset + (np.clip(knots[:, None], rest_lo, rest_hi) - knots[:, None] * P[4]) @ P[3]
    return float(np.interp(float(target), values, knots))


@dataclass(frozen=True)
class BracketingInverse:
    """Exact per-sample inverse of a strictly increasing rate-independent model.

    At each sample, with the forward state z fixed, the next-step map
    :math:`f(u) = o + \\sum_c w_c F_{r_c}[\\phi_c(u)]` (given z) is strictly increasing, so
    :math:`f(u) = y^*` has one root on the valid range; it is bracketed by the range ends and
    found by Illinois regula falsi until :math:`|f(u) - y^*| \\le` ``tolerance``. The map is
    continuous and piecewise linear (classical PI) or piecewise quadratic (modified PI), so the
    iteration converges superlinearly once both bracket ends lie on one piece.
    A target outside :math:`[f(u_{lo}), f(u_{hi})]` gives the range end and sets the clamp flag.

    Attributes
    ----------
    forward : PIParameters or ModifiedPIParameters
        A model whose :meth:`check_invertible` passes (strictly increasing next-step map).
    valid_input_range : tuple of float
        (low, high), input units.
    tolerance : float
        Absolute tolerance on the output, output units (> 0).
    """

    forward: PIParameters | ModifiedPIParameters | GeneralizedPIParameters | KPParameters
    valid_input_range: tuple[float, float]
    tolerance: float
    _P: np.ndarray = field(init=False, repr=False, compare=False)
    _E: np.ndarray = field(init=False, repr=False, compare=False)
    _slope_ref: float = field(init=False, repr=False, compare=False)

    kind = "bracketing"

    def __post_init__(self) -> None:
        object.__setattr__(self, "valid_input_range", _check_range(self.valid_input_range))
        tol = float(self.tolerance)
        if not (math.isfinite(tol) and tol > 0):
            raise InvalidParameterError(f"tolerance: expected a finite value > 0 (output units), got {self.tolerance!r}")
        object.__setattr__(self, "tolerance", tol)
        self.forward.check_invertible()
        P = self.forward.channels()
        P.setflags(write=False)
        object.__setattr__(self, "_P", P)
        E = self.forward.envelope_array() if isinstance(self.forward, GeneralizedPIParameters) else _NO_ENVELOPE
        object.__setattr__(self, "_E", E)
        lo, hi = self.valid_input_range
        ends = self.forward.evaluate(np.array([lo, hi]), self.forward.virgin_state(lo))
        # mean slope of the loading curve over the range: first step of the bracket search
        object.__setattr__(self, "_slope_ref", float(max(ends[1] - ends[0], 1e-300) / (hi - lo)))

    @classmethod
    def from_forward(
        cls,
        forward: PIParameters | ModifiedPIParameters | GeneralizedPIParameters | KPParameters,
        valid_input_range: tuple[float, float],
        tolerance: float | None = None,
    ) -> BracketingInverse:
        """Build with the default tolerance ``1e-12 * (f(high) - f(low))`` on the virgin
        loading curve when ``tolerance`` is None."""
        lo, hi = _check_range(valid_input_range)
        if tolerance is None:
            ends = forward.evaluate(np.array([lo, hi]), forward.virgin_state(lo))
            span = abs(float(ends[1] - ends[0]))
            tolerance = DEFAULT_RELATIVE_TOLERANCE * max(span, 1e-300)
        return cls(forward=forward, valid_input_range=(lo, hi), tolerance=tolerance)

    def _initial(self, initial_state: ArrayLike | None, targets: np.ndarray) -> np.ndarray:
        if initial_state is None:
            return self.forward.virgin_state(resting_input(self.forward, float(targets[0]), self.valid_input_range))
        return as_state(self.forward, initial_state)

    def predict(self, targets: np.ndarray, initial_state: np.ndarray | None = None) -> np.ndarray:
        """Commands u for output targets y, shape (n_samples,); see
        :meth:`InversePrandtlIshlinskii.predict` for the arguments."""
        y = _as_signal(targets, "targets")
        z = self._initial(initial_state, y)
        clamped = np.zeros(y.size, dtype=np.bool_)
        lo, hi = self.valid_input_range
        flag = np.array([0.0, np.nan])
        return _k._bracket_apply(y, self._P, self._E, self.forward.offset, z, lo, hi, self.tolerance, self._slope_ref, flag, clamped)

    def step(self, target: float, state: np.ndarray) -> tuple[float, np.ndarray, bool]:
        """Pure step: ``(command, new_state, clamped)``; ``state`` is not modified."""
        z = as_state(self.forward, state, "state")
        flag = np.array([0.0, np.nan])
        lo, hi = self.valid_input_range
        u = _k._bracket_step(float(target), self._P, self._E, self.forward.offset, z, lo, hi, self.tolerance, self._slope_ref, flag)
        return float(u), z, bool(flag[0])

    def compensator(self, initial_input: float | None = None) -> Compensator:
        """A streaming :class:`Compensator` starting virgin at ``initial_input``."""
        return Compensator(self, initial_input=initial_input)


InverseModel: TypeAlias = InversePrandtlIshlinskii | InverseGeneralizedPI | BracketingInverse

_ANALYTIC_PI, _ANALYTIC_GPI, _BRACKETING = 0, 1, 2


class Compensator:
    """Streaming hysteresis compensator: desired output → input command, one sample at a time.

    For the rig: target = desired sphere angle (rad), command = motor angle (rad). The state
    is the forward model's play state (what the plant's hysteresis is believed to hold).

    Parameters
    ----------
    inverse : InversePrandtlIshlinskii, InverseGeneralizedPI or BracketingInverse
        The immutable inverse to run.
    initial_input : float, optional
        Input at which the plant rests, virgin, at start and on :meth:`reset` without
        arguments (input units). Default: middle of the valid input range.

    Attributes
    ----------
    clamped : bool
        True when the last :meth:`step` clamped the command to the valid input range (the
        target was not reachable from the current state).

    Examples
    --------
    >>> inv = InversePrandtlIshlinskii.from_forward(PIParameters((0.0, 1.0), (1.0, 1.0)), (-10.0, 10.0))
    >>> comp = inv.compensator(initial_input=0.0)
    >>> [comp.step(y) for y in (1.0, 3.0, 5.0, 4.0)]
    [1.0, 2.0, 3.0, 2.0]
    >>> comp.step(100.0), comp.clamped
    (10.0, True)
    """

    __slots__ = (
        "inverse", "clamped", "_z", "_flag", "_P", "_E", "_offset", "_lo", "_hi", "_v_lo", "_v_hi",
        "_tol", "_slope_ref", "_initial_input", "_mode",
    )

    def __init__(self, inverse: InverseModel, initial_input: float | None = None) -> None:
        self.inverse = inverse
        lo, hi = inverse.valid_input_range
        self._lo = lo
        self._hi = hi
        self._offset = float(inverse.forward.offset)
        self._E = _NO_ENVELOPE
        self._tol = 0.0
        self._slope_ref = 1.0
        self._v_lo = self._v_hi = 0.0
        if isinstance(inverse, InversePrandtlIshlinskii):
            self._mode = _ANALYTIC_PI
            self._P = inverse._Q
            self._flag = np.zeros(1 + self._P.shape[1])
        elif isinstance(inverse, InverseGeneralizedPI):
            self._mode = _ANALYTIC_GPI
            self._P = inverse._Q
            self._E = inverse._E
            self._v_lo, self._v_hi = inverse._v_range
            self._flag = np.zeros(1 + self._P.shape[1])
        else:
            self._mode = _BRACKETING
            self._P = inverse._P
            self._E = inverse._E
            self._flag = np.array([0.0, np.nan])  # [clamped, previous command]
            self._tol = inverse.tolerance
            self._slope_ref = inverse._slope_ref
        self._initial_input = 0.5 * (lo + hi) if initial_input is None else float(initial_input)
        self.clamped = False
        self._z = np.empty(0)
        self.reset()
        # no warm-up: the kernels compile on the first step (a control loop on a target runs the
        # C form of the compensator, so constructing one here must not cost a JIT compilation)

    def reset(self, input_value: float | None = None, state: np.ndarray | None = None) -> None:
        """Restart from a virgin plant at rest at ``input_value`` (input units; default: the
        constructor's ``initial_input``), or from an explicit forward ``state``."""
        if state is not None and input_value is not None:
            raise TypeError("reset: give input_value or state, not both")
        fwd = self.inverse.forward
        if state is not None:
            z = as_state(fwd, state, "state")
            u_prev = np.nan
        else:
            u0 = self._initial_input if input_value is None else float(input_value)
            if not math.isfinite(u0):
                raise InvalidParameterError(f"input_value: expected a finite input, got {input_value!r}")
            u_prev = min(max(u0, self._lo), self._hi)
            z = fwd.virgin_state(u_prev)
        self._z = np.ascontiguousarray(z, dtype=float)
        if self._mode == _BRACKETING:
            self._flag[1] = u_prev  # where the bracket search starts
        self.clamped = False

    @property
    def state(self) -> np.ndarray:
        """Copy of the forward model state (input units)."""
        return self._z.copy()

    def step(self, target: float) -> float:
        """Command for one control period: the input that makes the model output ``target``.

        Advances the state; sets :attr:`clamped`. Cost: one compiled call, no allocation.
        """
        mode = self._mode
        if mode == _ANALYTIC_PI:
            u = _k._analytic_step(target, self._P, self._offset, self._z, self._lo, self._hi, self._flag)
        elif mode == _BRACKETING:
            u = _k._bracket_step(target, self._P, self._E, self._offset, self._z, self._lo, self._hi, self._tol, self._slope_ref, self._flag)
        else:
            u = _k._gpi_analytic_step(
                target, self._P, self._E, self._offset, self._z, self._lo, self._hi, self._v_lo, self._v_hi, self._flag
            )
        self.clamped = self._flag.item(0) != 0.0
        return u

    def apply(self, targets: np.ndarray, *, return_clamped: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Commands for a whole target signal (shape (n_samples,)), continuing from the
        current state; :attr:`clamped` reports the last sample. With ``return_clamped``,
        also return the per-sample clamp flags (bool array)."""
        y = _as_signal(targets, "targets")
        clamped = np.zeros(y.size, dtype=np.bool_)
        if self._mode == _ANALYTIC_PI:
            out = _k._analytic_apply(y, self._P, self._offset, self._z, self._lo, self._hi, clamped)
        elif self._mode == _BRACKETING:
            out = _k._bracket_apply(
                y, self._P, self._E, self._offset, self._z, self._lo, self._hi, self._tol, self._slope_ref, self._flag, clamped
            )
        else:
            out = _k._gpi_analytic_apply(y, self._P, self._E, self._offset, self._z, self._lo, self._hi, self._v_lo, self._v_hi, clamped)
        self.clamped = bool(clamped[-1]) if y.size else False
        return (out, clamped) if return_clamped else out
