"""Fewer points for a line figure, keeping what a pixel column shows: its lowest and highest value.

A figure of a 40 s run at 1 kHz draws 40 001 points per line on an axis about 800 pixels wide;
the renderer then spends its time on segments that land on the same pixel column. Min–max
decimation (the envelope used by oscilloscopes and by plotting libraries for long records)
cuts the record into ``n_buckets`` consecutive blocks of samples and keeps, from each block,
the sample with the lowest and the one with the highest value, in time order. With at least
two blocks per pixel column the drawn line covers the same pixels as the full record: every
extreme (a spike, an overshoot, the peak of a residual) is still drawn, exactly where it was.

Missing values (NaN: a line with gaps) stay gaps: a block that holds one keeps its first NaN
too, so the line is still broken there.

This is for drawing only; no metric or fit reads decimated data.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dhcvt.acquisition.errors import InvalidParameterError

__all__ = ["DEFAULT_BUCKETS", "minmax_decimate"]

#: Blocks per line: more than twice the pixel width of the widest axes the figures draw
#: (9 in at 110-120 dpi, about 800-900 pixels of axes).
DEFAULT_BUCKETS = 2000


def minmax_decimate(
    x: ArrayLike, y: ArrayLike, n_buckets: int = DEFAULT_BUCKETS
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The samples of a line to draw: per block of samples its minimum and maximum (module docstring).

    Parameters
    ----------
    x, y : array_like, shape (n_samples,)
        The line (``x`` in drawing order, typically time).
    n_buckets : int
        Number of consecutive blocks, >= 1. A line of at most ``2 * n_buckets`` samples is
        returned as it is.

    Returns
    -------
    (x, y) : tuple of ndarray
        A subsequence of the samples, in their order: the first and last sample, and from each
        block the samples of its lowest and highest value (and its first NaN, where it has one).
    """
    if isinstance(n_buckets, bool) or int(n_buckets) != n_buckets or n_buckets < 1:
        raise InvalidParameterError(f"n_buckets: expected an integer >= 1, got {n_buckets!r}")
    xs = np.asarray(x, dtype=float)
    ys = np.asarray(y, dtype=float)
    if xs.ndim != 1 or ys.shape != xs.shape:
        raise InvalidParameterError(
            f"x, y: expected two 1-D arrays of the same length, got shapes {xs.shape} and {ys.shape}"
        )
    n = ys.size
    if n <= 2 * int(n_buckets):
        return xs, ys
    size = -(-n // int(n_buckets))  # samples per block (the last block may be shorter)
    blocks = -(-n // size)
    padded = np.full(blocks * size, np.nan)
    padded[:n] = ys
    rows = padded.reshape(blocks, size)
    missing = np.isnan(rows)
    missing[-1, n - (blocks - 1) * size:] = False  # the padding is not a gap
    start = np.arange(blocks) * size
    lowest = start + np.argmin(np.where(np.isnan(rows), np.inf, rows), axis=1)
    highest = start + np.argmax(np.where(np.isnan(rows), -np.inf, rows), axis=1)
    gaps = (start + np.argmax(missing, axis=1))[missing.any(axis=1)]
    keep = np.unique(np.concatenate([lowest, highest, gaps, [0, n - 1]]))
    keep = keep[keep < n]
    return xs[keep], ys[keep]
