"""Min-max decimation of the figures' lines: every block's extremes kept, in order, gaps kept."""

from __future__ import annotations

import numpy as np
import pytest

from dhcvt.acquisition.errors import InvalidParameterError
from dhcvt.ident.plot_decimation import minmax_decimate


def _noisy_record(n: int, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    y = np.sin(2 * np.pi * 0.3 * t) + 0.05 * rng.standard_normal(n)
    y[[1234, 20_000, 33_333]] = [5.0, -4.0, 3.0]  # spikes a plain stride would miss
    return t, y


def test_keeps_a_subsequence_in_order_with_first_and_last_sample() -> None:
    t, y = _noisy_record(40_001)
    td, yd = minmax_decimate(t, y, n_buckets=500)
    idx = np.searchsorted(t, td)
    assert np.all(np.diff(idx) > 0)  # strictly in time order, no sample twice
    np.testing.assert_array_equal(t[idx], td)
    np.testing.assert_array_equal(y[idx], yd)  # samples of the record, not interpolated
    assert idx[0] == 0 and idx[-1] == t.size - 1
    assert td.size <= 2 * 500 + 2


def test_every_block_keeps_its_lowest_and_highest_value() -> None:
    t, y = _noisy_record(40_001)
    n_buckets = 500
    td, yd = minmax_decimate(t, y, n_buckets=n_buckets)
    size = -(-t.size // n_buckets)
    for start in range(0, t.size, size):
        block = slice(start, start + size)
        inside = (td >= t[block][0]) & (td <= t[block][-1])
        assert yd[inside].max() == y[block].max()
        assert yd[inside].min() == y[block].min()
    for spike_t, spike_y in ((1.234, 5.0), (20.0, -4.0), (33.333, 3.0)):
        assert np.any((np.abs(td - spike_t) < 1e-9) & (yd == spike_y))


def test_a_gap_stays_a_gap() -> None:
    t, y = _noisy_record(40_001)
    y[10_050:12_000] = np.nan  # e.g. the tracking error outside the motion phase
    td, yd = minmax_decimate(t, y, n_buckets=500)
    gap = np.isnan(yd)
    assert gap.any()
    assert np.all((td[gap] >= t[10_050]) & (td[gap] < t[12_000]))
    # the finite samples on both sides of the gap are not joined by one segment
    before, after = np.flatnonzero(td < t[10_050])[-1], np.flatnonzero(td >= t[12_000])[0]
    assert np.isnan(yd[before + 1:after]).any()


def test_short_lines_are_returned_unchanged() -> None:
    t = np.arange(1000) * 1e-3
    y = np.cos(t)
    td, yd = minmax_decimate(t, y, n_buckets=500)
    np.testing.assert_array_equal(td, t)
    np.testing.assert_array_equal(yd, y)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_bad_bucket_count_names_the_parameter(bad: object) -> None:
    with pytest.raises(InvalidParameterError, match="n_buckets"):
        minmax_decimate(np.arange(10.0), np.arange(10.0), n_buckets=bad)  # type: ignore[arg-type]


def test_mismatched_lengths_name_the_arguments() -> None:
    with pytest.raises(InvalidParameterError, match="x, y: expected two 1-D arrays of the same length"):
        minmax_decimate(np.arange(10.0), np.arange(9.0))
