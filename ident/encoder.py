"""Quadrature encoder counts → unwrapped counts → angles.

A hardware counter of ``counter_bits`` bits wraps modulo ``2**counter_bits``. Between two samples
the shaft moves far less than half the counter range, so the true increment is the raw increment
reduced into ``[-2**(bits-1), 2**(bits-1))``::

    Δn_k = ((c_k − c_{k−1} + 2**(bits−1)) mod 2**bits) − 2**(bits−1)
    n_k  = c_0 + Σ_{j≤k} Δn_j

This works for unsigned (``0 … 2**bits − 1``) and two's-complement signed counters alike, since
both differ from the true count by a multiple of ``2**bits``. The angle is
``θ_k = 2π·n_k / counts_per_rev`` (rad), with ``counts_per_rev`` the quadrature-decoded
counts per shaft revolution (for example 2000 for the load encoder, report appendix B.2).

Examples
--------
>>> unwrap_counts([65534, 65535, 0, 1], counter_bits=16).tolist()
[65534, 65535, 65536, 65537]
>>> u = EncoderUnwrapper(counter_bits=8)
>>> [u.update(c) for c in (250, 3, 251)]
[250, 259, 251]
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from dhcvt.ident.errors import InvalidParameterError

__all__ = ["EncoderUnwrapper", "counts_to_angle_rad", "unwrap_counts"]


def _check_counter_bits(counter_bits: int | None) -> None:
    if counter_bits is None:
        return
    if isinstance(counter_bits, bool) or not isinstance(counter_bits, (int, np.integer)):
        raise InvalidParameterError(
            f"counter_bits must be an int in [2, 63] or None, got {counter_bits!r}"
        )
    if not 2 <= int(counter_bits) <= 63:
        raise InvalidParameterError(f"counter_bits must be in [2, 63] or None, got {counter_bits!r}")


def _check_counts_per_rev(counts_per_rev: float) -> None:
    if isinstance(counts_per_rev, bool) or not (
        isinstance(counts_per_rev, (int, float, np.integer, np.floating))
        and math.isfinite(counts_per_rev)
        and counts_per_rev > 0
    ):
        raise InvalidParameterError(
            f"counts_per_rev must be a finite number > 0 (counts per revolution), got {counts_per_rev!r}"
        )


def _as_int_counts(counts: ArrayLike, name: str = "counts") -> np.ndarray:
    arr = np.asarray(counts)
    if arr.ndim != 1:
        raise InvalidParameterError(f"{name} must be 1-D, shape (n_samples,), got shape {arr.shape}")
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)):
            raise InvalidParameterError(f"{name} contains NaN or infinite values")
        if not np.all(arr == np.round(arr)):
            raise InvalidParameterError(f"{name} must hold whole encoder counts, got fractional values")
    elif arr.dtype.kind not in "iub":
        raise InvalidParameterError(f"{name} must be numeric encoder counts, got dtype {arr.dtype}")
    return arr.astype(np.int64)


def unwrap_counts(counts: ArrayLike, counter_bits: int | None) -> np.ndarray:
    """Undo the wrap-around of a hardware encoder counter.

    Parameters
    ----------
    counts : array_like, shape (n_samples,)
        Raw counter readings (integers, or floats holding whole numbers).
    counter_bits : int or None
        Width of the hardware counter in bits (2 … 63). ``None`` means the counts never wrap
        (already unwrapped, e.g. a 64-bit software count); they are returned as int64.

    Returns
    -------
    numpy.ndarray of int64, shape (n_samples,)
        Continuous counts; the first sample keeps its raw value.

    Notes
    -----
    Assumes that the shaft moves less than half the counter range between two samples
    (``2**(bits−1)`` counts); faster motion is indistinguishable from a wrap.
    """
    _check_counter_bits(counter_bits)
    raw = _as_int_counts(counts)
    if counter_bits is None or raw.size == 0:
        return raw.copy()
    modulus = np.int64(1) << np.int64(counter_bits)
    half = modulus >> np.int64(1)
    steps = np.mod(np.diff(raw) + half, modulus) - half
    out = np.empty_like(raw)
    out[0] = raw[0]
    np.cumsum(steps, out=out[1:])
    out[1:] += raw[0]
    return out


def counts_to_angle_rad(
    counts: ArrayLike, counts_per_rev: float, counter_bits: int | None
) -> np.ndarray:
    """Encoder counts → shaft angle in rad, θ = 2π·n/counts_per_rev, after unwrapping.

    Parameters
    ----------
    counts : array_like, shape (n_samples,)
        Raw counter readings.
    counts_per_rev : float
        Quadrature-decoded counts per shaft revolution (> 0).
    counter_bits : int or None
        Counter width in bits, see :func:`unwrap_counts`.

    Returns
    -------
    numpy.ndarray of float64, shape (n_samples,)
        Angle in rad; the first sample is ``2π·counts[0]/counts_per_rev``.

    Examples
    --------
    >>> counts_to_angle_rad([0, 500, 1000], counts_per_rev=2000, counter_bits=16).round(6).tolist()
    [0.0, 1.570796, 3.141593]
    """
    _check_counts_per_rev(counts_per_rev)
    return unwrap_counts(counts, counter_bits).astype(np.float64) * (2.0 * math.pi / float(counts_per_rev))


class EncoderUnwrapper:
    """Incremental counter unwrapping for the online (1 kHz) path.

    Same rule as :func:`unwrap_counts`, one sample at a time, with plain Python ints.

    Parameters
    ----------
    counter_bits : int or None
        Counter width in bits; ``None`` passes counts through.
    """

    def __init__(self, counter_bits: int | None) -> None:
        _check_counter_bits(counter_bits)
        self.counter_bits = counter_bits
        self._modulus = None if counter_bits is None else 1 << int(counter_bits)
        self._half = 0 if counter_bits is None else 1 << (int(counter_bits) - 1)  # used with a modulus
        self._last_raw: int | None = None
        self._count = 0

    @property
    def count(self) -> int:
        """The latest unwrapped count (0 before the first update)."""
        return self._count

    def update(self, raw_count: int) -> int:
        """Feed one raw counter reading, return the unwrapped count."""
        raw = int(raw_count)
        if self._modulus is None:
            self._count = raw
        elif self._last_raw is None:
            self._count = raw
        else:
            step = ((raw - self._last_raw + self._half) % self._modulus) - self._half
            self._count += step
        self._last_raw = raw
        return self._count

    def reset(self) -> None:
        """Forget the history; the next reading is taken as is."""
        self._last_raw = None
        self._count = 0
