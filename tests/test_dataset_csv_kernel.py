"""The compiled CSV formatter writes exactly the text of the format's ``%`` template
(``ident.dataset.row_template``: C's ``%.12g`` for floats, ``%d`` counts, ``%s`` time) or
declines, and the writer then uses the template."""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dhcvt.datasets import _csv_kernel as ck
from dhcvt.datasets.writer import DatasetWriter
from dhcvt.datasets.dataset import row_template

COLS = ("t_s", "flywheel_counts", "load_counts", "motor_counts", "a_rad", "b_Nm")
TEMPLATE = row_template(COLS)
KINDS = ck.column_kinds(TEMPLATE)
ENC = {"flywheel": (2000, 32), "load": (2000, 32), "motor": (2000, 32)}


def _g12(x: float) -> str | None:
    out = np.empty(64, np.uint8)
    n = ck.format_g12(out, 0, x, ck.POW10_HI, ck.POW10_LO, ck.POW10_SCALE, np.empty(12, np.uint8))
    return None if n < 0 else out[:n].tobytes().decode("ascii")


def _near_tie(x: float) -> bool:
    """True when x·10**(11−E) is within 1e-9 of n + 1/2 for E around the decimal exponent."""
    e0 = math.floor(math.log10(abs(x)))
    for e in (e0 - 1, e0, e0 + 1):
        y = Fraction(abs(x)) * Fraction(10) ** (11 - e)
        if abs(y - math.floor(y) - Fraction(1, 2)) < Fraction(1, 10**9):
            return True
    return False


@settings(max_examples=3000, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True) | st.integers(0, 2**64 - 1).map(
    lambda bits: float(np.array(bits, dtype=np.uint64).view(np.float64))))  # any bit pattern too
def test_any_float_is_written_as_percent_12g_or_declined(x):
    text = _g12(x)
    if text is not None:
        assert text == "%.12g" % x
    else:  # declined only where documented: non-finite or near a tie
        assert not math.isfinite(x) or _near_tie(x)


@pytest.mark.parametrize("x", [
    0.0, -0.0, 1.0, -1.0, 0.5, 0.1, 1e-4, 1e-5, 9.99999999999e-5, 9.9999999999949e-5,  # %g switch at 1e-4
    999999999999.0, 999999999999.4, 999999999999.6, 1e12, 1e11, 99999999999.96,       # and at 1e12
    2.0 ** -20, 1.0 / 3.0, -2.0 / 3.0, 1e-280, 1e280, 123456.789, 4294967295.0,
    5e-324, 2.2250738585072014e-308, 1e-300, 8.618079171035e-290, 1.7976931348623157e308, 1e300,  # extremes
])
def test_edge_values_match_the_c_format(x):
    assert _g12(x) == "%.12g" % x


def test_exact_ties_and_non_finite_values_are_declined():
    # 123456789012.5 is exact in binary and a tie at 12 digits: C rounds it to even (…012)
    for x in (123456789012.5, -1234567.890625, math.inf, -math.inf, math.nan):  # both exact in binary
        assert _g12(x) is None


def test_rows_match_the_template_including_counts_and_time(rng):
    rows = [(k * 0.001, int(a), 0, 2**32 - 1, float(x), float(y)) for k, a, x, y in
            zip(range(300), rng.integers(0, 2**32, 300), rng.normal(size=300) * 1e-3, rng.standard_cauchy(300))]
    rows[5] = (0.005, 3.0, 0, 7, 0, True)  # integral float count, int and bool floats: as %d / %.12g
    expected = ("".join(TEMPLATE % r for r in rows)).encode()
    assert ck.format_rows(rows, KINDS) == expected


@pytest.mark.parametrize("bad", [(0.0, 1.5, 0, 0, 0.0, 0.0), (0.0, -1, 0, 0, 0.0, 0.0),
                                 (0.0, 2**60, 0, 0, 0.0, 0.0), (0.0, 0, 0, 0, "x", 0.0),
                                 (0.0, 0, 0, 0, 123456789012.5, 0.0)])
def test_values_it_does_not_write_send_the_block_to_the_template(bad):
    assert ck.format_rows([(0.0, 1, 2, 3, 0.25, -0.5), bad], KINDS) is None


def test_writer_text_equals_template_when_the_kernel_declines(tmp_path):
    # a tie, a huge count and a non-integral count in one dataset: the template writes them
    rows = [(0.0, 1, 2, 3, 123456789012.5, 1.0), (0.001, 2**60, 2, 3, 0.1, 2.0), (0.002, 1.75, 2, 3, 0.2, 3.0)]
    enc = {"flywheel": (2000, 64), "load": (2000, 32), "motor": (2000, 32)}
    with DatasetWriter(tmp_path / "d", COLS, experiment="t", parameters={}, encoders=enc) as w:
        for r in rows:
            w.append(r)
    body = (tmp_path / "d" / "data.csv").read_text().split("\n", 1)[1]
    assert body == "".join(TEMPLATE % r for r in rows)
    assert body.splitlines()[0].split(",")[4] == "123456789012"  # round half to even


def test_templates_it_does_not_reproduce_are_refused():
    assert ck.column_kinds("%s,%d,%.6g\n") is None
    assert ck.column_kinds("%s,%s\n") is None
    assert ck.column_kinds(TEMPLATE).tolist() == [0, 1, 1, 1, 2, 2]


def test_block_of_many_rows_matches(rng):
    rows = [(k * 0.001, k, k, k, *map(float, rng.normal(size=2) * 10.0 ** rng.integers(-30, 30, 2)))
            for k in range(2000)]
    flat = tuple(itertools.chain.from_iterable(rows))
    assert ck.format_rows(rows, KINDS) == ((TEMPLATE * len(rows)) % flat).encode()
