"""Second-order (bang-bang acceleration) motion profile for the load (report fig. 4.5, eq. 4.6).

One stroke of height h_m in time t_m accelerates at +a_max for t_m/2 and decelerates at −a_max
for t_m/2, so h_m = a_max·(t_m/2)² and::

    a_max = 4·h_m / t_m²        (4 rad/s² for h_m = 4 rad, t_m = 2 s)

The report's eq. 4.6 prints ``4·h_m/t_m = 8 rad/s²``; that expression has units of rad/s and is
not the profile's acceleration (see :mod:`acquisition.control.servo` for how the servo design
treats it). The peak velocity is 2·h_m/t_m (4 rad/s).

:class:`StrokeProfile` repeats the stroke out and back with dwells: the position is a trapezoid
in time with smooth (parabolic) edges, the "trapezoidal position profile" of report §4.1::

    0 ──dwell── ↗ h_m ──dwell── ↘ 0 ──dwell── ↗ h_m ...

Examples
--------
>>> p = StrokeProfile()
>>> p.max_acceleration_rad_per_s2, p.peak_velocity_rad_per_s
(4.0, 4.0)
>>> [round(p.position_rad(t), 3) for t in (0.0, 1.0, 2.0, 3.0, 4.0)]
[0.0, 0.0, 2.0, 4.0, 4.0]
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numba import njit

from dhcvt.hysteresis.errors import InvalidParameterError


@dataclass(frozen=True)
class StrokeProfile:
    """Repeated second-order strokes between 0 and ``stroke_rad``, with dwells.

    Parameters
    ----------
    stroke_rad : float
        h_m, rad (report: 4). Negative strokes go the other way.
    stroke_time_s : float
        t_m, duration of one stroke, s (report: 2).
    dwell_s : float
        Rest before each stroke (and at each end), s, ≥ 0.
    n_strokes : int | None
        Number of strokes (out and back count one each); None repeats forever.
    """

    stroke_rad: float = 4.0
    stroke_time_s: float = 2.0
    dwell_s: float = 1.0
    n_strokes: int | None = None

    def __post_init__(self) -> None:
        if not math.isfinite(self.stroke_rad):
            raise InvalidParameterError(f"StrokeProfile.stroke_rad must be finite, got {self.stroke_rad!r}")
        if not (math.isfinite(self.stroke_time_s) and self.stroke_time_s > 0):
            raise InvalidParameterError(
                f"StrokeProfile.stroke_time_s must be finite and > 0, got {self.stroke_time_s!r}"
            )
        if not (math.isfinite(self.dwell_s) and self.dwell_s >= 0):
            raise InvalidParameterError(f"StrokeProfile.dwell_s must be finite and >= 0, got {self.dwell_s!r}")
        if self.n_strokes is not None and not (isinstance(self.n_strokes, int) and self.n_strokes >= 0):
            raise InvalidParameterError(
                f"StrokeProfile.n_strokes must be None or an int >= 0, got {self.n_strokes!r}"
            )

    @property
    def max_acceleration_rad_per_s2(self) -> float:
        """a_max = 4·h_m/t_m², rad/s² (magnitude)."""
        return 4.0 * abs(self.stroke_rad) / self.stroke_time_s**2

    @property
    def peak_velocity_rad_per_s(self) -> float:
        """2·h_m/t_m, rad/s (magnitude)."""
        return 2.0 * abs(self.stroke_rad) / self.stroke_time_s

    @property
    def period_s(self) -> float:
        """Duration of one dwell + stroke, s."""
        return self.dwell_s + self.stroke_time_s

    def _phase(self, t_s: float) -> tuple[int, float]:
        """(stroke index, time into that stroke's movement; < 0 while dwelling)."""
        if t_s <= 0.0:
            return 0, -1.0
        k = int(t_s // self.period_s)
        if self.n_strokes is not None and k >= self.n_strokes:
            return self.n_strokes, -1.0
        return k, t_s - k * self.period_s - self.dwell_s

    def _sample(self, t_s: float) -> tuple[float, float, float]:
        k, tau = self._phase(float(t_s))
        h, tm = self.stroke_rad, self.stroke_time_s
        start = 0.0 if k % 2 == 0 else h
        direction = 1.0 if k % 2 == 0 else -1.0
        a = self.max_acceleration_rad_per_s2 * math.copysign(1.0, h) if h != 0 else 0.0
        if tau < 0.0:
            return start, 0.0, 0.0
        half = 0.5 * tm
        if tau < half:
            s, v, acc = 0.5 * a * tau * tau, a * tau, a
        else:
            r = tm - tau
            s, v, acc = h - 0.5 * a * r * r, a * r, -a
        return start + direction * s, direction * v, direction * acc

    def sample_array(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`sample` for an array of times (same formulas, elementwise, in one compiled pass).

        The values equal :meth:`sample`'s; the velocity and acceleration of a dwell after a stroke
        back are ``-0.0`` (the direction times zero), as a product of arrays gives them.
        """
        t = np.asarray(t_s, dtype=float)
        h = float(self.stroke_rad)
        a = self.max_acceleration_rad_per_s2 * math.copysign(1.0, h) if h != 0 else 0.0
        position, velocity, acceleration = np.empty(t.shape), np.empty(t.shape), np.empty(t.shape)
        n_strokes = -1 if self.n_strokes is None else int(self.n_strokes)
        _sample_strokes(np.ascontiguousarray(t.reshape(-1)), float(self.period_s), float(self.dwell_s), n_strokes,
                        h, float(self.stroke_time_s), a, position.reshape(-1), velocity.reshape(-1),
                        acceleration.reshape(-1))
        return position, velocity, acceleration

    def sample(self, t_s: float) -> tuple[float, float, float]:
        """(position rad, velocity rad/s, acceleration rad/s²) at t_s in one evaluation."""
        return self._sample(t_s)

    def position_rad(self, t_s: float) -> float:
        """Reference load position at time t_s since the profile's start, rad."""
        return self._sample(t_s)[0]

    def velocity_rad_per_s(self, t_s: float) -> float:
        """Reference load velocity, rad/s."""
        return self._sample(t_s)[1]

    def acceleration_rad_per_s2(self, t_s: float) -> float:
        """Reference load acceleration, rad/s² (piecewise constant)."""
        return self._sample(t_s)[2]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StrokeProfile:
        return cls(**d)


@njit(cache=True)
def _sample_strokes(t_s, period_s, dwell_s, n_strokes, h, tm, a, position, velocity, acceleration):  # pragma: no cover - compiled
    """:meth:`StrokeProfile.sample` of each time (``n_strokes`` < 0: repeated forever), in place.

    The operations of :meth:`StrokeProfile._sample` in its order, with the stroke index kept as a
    float (``//`` of floats is Python's floor division, as numpy's ``floor_divide``), so a time
    that is not finite gives NaN instead of an error; no fast-math, so every value is the IEEE
    double the scalar form gives (a zero velocity or acceleration times the direction: ``-0.0``
    after a stroke back, where the scalar form returns ``0.0``).
    """
    half = 0.5 * tm
    for i in range(t_s.shape[0]):
        t = t_s[i]
        k = t // period_s
        tau = t - k * period_s - dwell_s
        resting = t <= 0.0
        if resting:
            k = 0.0
        if n_strokes >= 0 and k >= n_strokes:
            k = float(n_strokes)
            resting = True
        if resting:
            tau = -1.0
        even = np.fmod(k, 2.0) == 0.0
        start = 0.0 if even else h
        direction = 1.0 if even else -1.0
        if tau < 0.0:  # dwelling
            s = 0.0
            v = 0.0
            acc = 0.0
        elif tau < half:
            s = 0.5 * a * tau * tau
            v = a * tau
            acc = a
        else:
            r = tm - tau
            s = h - 0.5 * a * r * r
            v = a * r
            acc = -a
        position[i] = start + direction * s
        velocity[i] = direction * v
        acceleration[i] = direction * acc
