"""The flywheel speed from whatever a log carries: an encoder, or a speed channel with dropouts.

A rig log has the flywheel encoder (``flywheel_counts``); an instrument log may have only a
speed, from a tachometer or a hall sensor (``flywheel_velocity_rad_per_s``, imported from rpm,
rad/s or Hz through a ``[speeds.flywheel]`` map table). A hall sensor's reading drops to 0 for
a sample now and then (a missed edge, a timer overflow): such a sample is not a speed.

* :func:`speed_dropouts` flags a sample as a dropout when it is below :data:`DROPOUT_FRACTION`
  of both the median of the :data:`DROPOUT_HALF_WINDOW` samples before it and the median of
  those after it. A flywheel of any real inertia cannot stop and restart between two samples,
  so this never flags a real stop (the samples after it are near zero too).
* :func:`stale_readings` flags a reading repeated bit for bit more than :data:`STALE_REPEATS`
  times in a row at a non-zero speed: a hall sensor's period counter that times out holds its
  last value while the flywheel keeps slowing (every repeat after the first is flagged).
* :func:`window_mean` and :func:`window_slope` average and differentiate over a time window
  ±h s by least squares on the actual time stamps (irregular sampling, no assumed fixed dt),
  with cumulative sums: O(n) for any window.
* :func:`flywheel_speed` is the speed used to find segments: the encoder angle's difference over
  ±h s, or the speed channel without its dropouts (interpolated over them).

This module never reads a ``truth_`` column.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dhcvt.ident._fit_support import _angle
from dhcvt.ident.errors import DatasetError

__all__ = [
    "DROPOUT_FRACTION",
    "DROPOUT_HALF_WINDOW",
    "SPEED_CHANNEL",
    "flywheel_speed",
    "has_flywheel_encoder",
    "speed_dropouts",
    "stale_readings",
    "window_mean",
    "window_slope",
]

#: Dataset column of a measured flywheel speed (a tachometer or hall sensor), rad/s.
SPEED_CHANNEL = "flywheel_velocity_rad_per_s"
#: Neighbours on each side compared with a sample to detect a dropout.
DROPOUT_HALF_WINDOW = 3
#: A sample below this fraction of its neighbours' median |speed| is a dropout.
DROPOUT_FRACTION = 0.2
#: More identical non-zero readings in a row than this are a held (stale) reading.
STALE_REPEATS = 25


def has_flywheel_encoder(ds: Any) -> bool:
    """True when the dataset carries the flywheel encoder counter."""
    return "flywheel_counts" in ds.data.columns


def speed_dropouts(speed_rad_per_s: np.ndarray, *, half_window: int = DROPOUT_HALF_WINDOW) -> np.ndarray:
    """Samples of a measured speed that are dropouts (module docstring), shape (n_samples,).

    Examples
    --------
    >>> speed_dropouts(np.array([10.0, 10.1, 0.0, 9.9, 9.8, 9.8, 0.0, 0.0, 0.0])).tolist()
    [False, False, True, False, False, False, False, False, False]
    """
    w = np.abs(np.asarray(speed_rad_per_s, dtype=float))
    n = w.size
    if n < 3:
        return np.zeros(n, dtype=bool)
    pad = np.pad(w, half_window, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(pad, 2 * half_window + 1)
    before = np.median(windows[:, :half_window], axis=1)
    after = np.median(windows[:, half_window + 1:], axis=1)
    return w < DROPOUT_FRACTION * np.minimum(before, after)


def stale_readings(speed_rad_per_s: np.ndarray, *, repeats: int = STALE_REPEATS) -> np.ndarray:
    """Readings a sensor held (module docstring), shape (n_samples,).

    Examples
    --------
    >>> w = np.array([5.0, 4.0] + [3.0] * 4 + [0.0] * 4)
    >>> stale_readings(w, repeats=3).astype(int).tolist()
    [0, 0, 0, 1, 1, 1, 0, 0, 0, 0]
    """
    w = np.asarray(speed_rad_per_s, dtype=float)
    out = np.zeros(w.size, dtype=bool)
    if w.size == 0:
        return out
    change = np.concatenate(([True], w[1:] != w[:-1], [True]))
    starts = np.nonzero(change)[0]
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        if b - a > repeats and w[a] != 0.0:
            out[a + 1:b] = True
    return out


def _window_bounds(t: np.ndarray, half_window_s: float) -> tuple[np.ndarray, np.ndarray]:
    lo = np.searchsorted(t, t - half_window_s, side="left")
    hi = np.searchsorted(t, t + half_window_s, side="right")
    return lo, hi


def window_mean(t_s: np.ndarray, y: np.ndarray, half_window_s: float) -> np.ndarray:
    """Mean of ``y`` over the samples within ±``half_window_s`` of each time stamp."""
    t = np.asarray(t_s, dtype=float)
    c = np.concatenate(([0.0], np.cumsum(np.asarray(y, dtype=float))))
    lo, hi = _window_bounds(t, half_window_s)
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)


def window_slope(t_s: np.ndarray, y: np.ndarray, half_window_s: float) -> np.ndarray:
    """Least-squares slope dy/dt over the samples within ±``half_window_s`` of each time stamp.

    The line y ≈ a + b·(t − t_k) is fitted to the window's actual (irregular) time stamps;
    b = S_ty / S_tt from cumulative sums. NaN where a window holds fewer than 2 distinct times.

    Examples
    --------
    >>> t = np.array([0.0, 0.002, 0.01, 0.013, 0.05, 0.052, 0.1])
    >>> np.round(window_slope(t, 3.0 * t + 1.0, 0.06), 9).tolist()
    [3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0]
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    t0 = t[0] if t.size else 0.0
    tc = t - t0  # conditioning: sums of small numbers
    cs = [np.concatenate(([0.0], np.cumsum(v))) for v in (np.ones_like(tc), tc, y, tc * tc, tc * y)]
    lo, hi = _window_bounds(t, half_window_s)
    n, st, sy, stt, sty = (c[hi] - c[lo] for c in cs)
    with np.errstate(invalid="ignore", divide="ignore"):
        var_t = stt - st * st / np.maximum(n, 1)
        slope = (sty - st * sy / np.maximum(n, 1)) / var_t
    return np.where(var_t > 1e-12 * np.maximum(stt, 1e-300), slope, np.nan)


def flywheel_speed(ds: Any, *, half_window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Flywheel speed (rad/s) for segment selection, and the mask of samples that measure it.

    From the encoder: the angle's least-squares slope over ±``half_window_s`` (every sample
    valid). From a speed channel: the channel with its dropouts (:func:`speed_dropouts`) and
    held readings (:func:`stale_readings`) replaced by linear interpolation in time, and marked
    invalid.

    Raises
    ------
    DatasetError
        Neither ``flywheel_counts`` nor ``flywheel_velocity_rad_per_s`` is in the dataset.
    """
    t = ds.data["t_s"].to_numpy(dtype=float)
    if has_flywheel_encoder(ds):
        return window_slope(t, _angle(ds, "flywheel"), half_window_s), np.ones(t.size, dtype=bool)
    if SPEED_CHANNEL in ds.data.columns:
        w = ds.data[SPEED_CHANNEL].to_numpy(dtype=float)
        valid = ~(speed_dropouts(w) | stale_readings(w))
        if valid.sum() >= 2 and not valid.all():
            w = w.copy()
            w[~valid] = np.interp(t[~valid], t[valid], w[valid])
        return w, valid
    raise DatasetError(
        f"{ds.path}: columns 'flywheel_counts' and '{SPEED_CHANNEL}' missing; expected the flywheel encoder or "
        "a flywheel speed channel (map one under [encoders.flywheel] or [speeds.flywheel])"
    )
