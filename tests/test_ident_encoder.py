"""Encoder counter unwrapping and counts → angle (ident.encoder)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dhcvt.ident.encoder import EncoderUnwrapper, counts_to_angle_rad, unwrap_counts
from dhcvt.ident.errors import InvalidParameterError


def test_unsigned_16_bit_wrap_forward_and_back():
    raw = np.array([65533, 65535, 1, 3, 1, 65535, 65530])
    # True path: -3, -1, +1, +3, +1, -1, -6 relative to 65536 (hand-computed).
    assert unwrap_counts(raw, 16).tolist() == [65533, 65535, 65537, 65539, 65537, 65535, 65530]


def test_signed_counter_gives_the_same_increments():
    signed = np.array([32766, 32767, -32768, -32767])  # int16 wrap at +32767
    out = unwrap_counts(signed, 16)
    assert np.diff(out).tolist() == [1, 1, 1]
    assert out.dtype == np.int64


def test_none_bits_passes_through_and_float_whole_counts_accepted():
    assert unwrap_counts(np.array([0.0, 70000.0, -5.0]), None).tolist() == [0, 70000, -5]


@settings(max_examples=50, deadline=None)
@given(
    bits=st.integers(min_value=4, max_value=32),
    start=st.integers(min_value=-(10**9), max_value=10**9),
    steps=st.lists(st.integers(min_value=-7, max_value=7), min_size=1, max_size=200),
)
def test_unwrap_recovers_any_path_slower_than_half_range(bits, start, steps):
    true = start + np.concatenate(([0], np.cumsum(steps))).astype(np.int64)
    raw = np.mod(true, 1 << bits)
    out = unwrap_counts(raw, bits)
    np.testing.assert_array_equal(out - out[0], true - true[0])
    online = EncoderUnwrapper(bits)
    got = np.array([online.update(int(c)) for c in raw])
    np.testing.assert_array_equal(got, out)


def test_counts_to_angle_quarter_turn_per_500_counts():
    angle = counts_to_angle_rad([0, 500, 2000, 2500], counts_per_rev=2000, counter_bits=None)
    np.testing.assert_allclose(angle, [0.0, math.pi / 2, 2 * math.pi, 2.5 * math.pi], rtol=0, atol=1e-15)


def test_unwrapper_reset_takes_next_reading_as_is():
    u = EncoderUnwrapper(8)
    u.update(250)
    u.update(5)
    assert u.count == 261
    u.reset()
    assert u.count == 0
    assert u.update(7) == 7


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"counts": [0, 1], "counter_bits": 1}, "counter_bits"),
        ({"counts": [0, 1], "counter_bits": 16.0}, "counter_bits"),
        ({"counts": [[0, 1]], "counter_bits": 16}, "1-D"),
        ({"counts": [0.0, 0.5], "counter_bits": 16}, "fractional"),
        ({"counts": [0.0, float("nan")], "counter_bits": 16}, "NaN"),
    ],
)
def test_bad_input_is_named(kwargs, match):
    with pytest.raises(InvalidParameterError, match=match):
        unwrap_counts(**kwargs)


def test_bad_counts_per_rev_is_named():
    with pytest.raises(InvalidParameterError, match="counts_per_rev"):
        counts_to_angle_rad([0, 1], counts_per_rev=0, counter_bits=16)
