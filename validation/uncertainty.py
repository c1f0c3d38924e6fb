"""Numbers rounded to their uncertainty, for the report and the terminal summary.

The convention of the GUM (JCGM 100:2008, §7.2.6): state the uncertainty with a few significant
digits (here one) and round the value to the same decimal place. ``0.3000088 ± 0.000137`` is
written ``0.3000 ± 0.0001``; very small or large values, and any whose uncertainty is 10 or more
(so that no trailing zero has to stand for a digit), get a common power of ten,
``(3.999 ± 0.007) × 10⁻³``, ``(1.2 ± 0.1) × 10³``.

Examples
--------
>>> format_uncertain(0.3000088, 0.000137)
'0.3000 ± 0.0001'
>>> format_uncertain(0.0039994, 7.4e-06)
'(3.999 ± 0.007) × 10⁻³'
>>> format_uncertain(1234.5, 96.0)
'(1.2 ± 0.1) × 10³'
>>> format_interval(0.01546, 0.015422, 0.015499)
'0.01546 ± 0.00004'
"""

from __future__ import annotations

import math

__all__ = ["format_interval", "format_uncertain", "rounding_exponent"]

_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")

#: Values whose magnitude is outside [SMALL, LARGE) are written with a common power of ten.
SMALL = 1e-2
LARGE = 1e5


def rounding_exponent(half_width: float) -> int:
    """Decimal exponent k of the uncertainty's one significant digit (its rounding unit is 10**k).

    The half-width is rounded to one significant digit first, so 0.096 gives k = −1 (0.1), not −2.

    >>> rounding_exponent(0.000137), rounding_exponent(0.096), rounding_exponent(40.0)
    (-4, -1, 1)
    """
    if not (math.isfinite(half_width) and half_width > 0):
        raise ValueError(f"half_width: expected a finite value > 0, got {half_width!r}")
    k = math.floor(math.log10(half_width))
    if round(half_width / 10.0**k) >= 10:  # 9.6e-2 → 1e-1
        k += 1
    return k


def _fixed(x: float, decimals: int) -> str:
    text = f"{x:.{max(decimals, 0)}f}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def format_uncertain(value: float, half_width: float, *, significant: int = 4) -> str:
    """``value ± half_width`` with the half-width at one significant digit and the value rounded there.

    Without a usable uncertainty (NaN, infinite or zero half-width) the value is given with
    ``significant`` digits and no ``±``; a non-finite value is written ``–``.
    """
    if not math.isfinite(value):
        return "–"
    if not (math.isfinite(half_width) and half_width > 0):
        return f"{value:.{significant}g}"
    k = rounding_exponent(half_width)
    unit = 10.0**k
    h = round(half_width / unit) * unit
    v = round(value / unit) * unit
    magnitude = max(abs(v), h)
    if k <= 0 and SMALL <= magnitude < LARGE:
        return f"{_fixed(v, -k)} ± {_fixed(h, -k)}"
    e = math.floor(math.log10(magnitude))
    scale = 10.0**e
    return f"({_fixed(v / scale, e - k)} ± {_fixed(h / scale, e - k)}) × 10{str(e).translate(_SUPERSCRIPT)}"


def format_interval(value: float, low: float, high: float, *, significant: int = 4) -> str:
    """A value with its (95 %) interval [low, high]: ``value ± half-width`` when the interval is
    symmetric about the value (within a tenth of its half-width), else ``value (low … high)``
    with all three rounded at the half-width's significant digit."""
    half = 0.5 * (high - low)
    if not (math.isfinite(half) and half > 0 and math.isfinite(value)):
        return format_uncertain(value, float("nan"), significant=significant)
    if abs((value - low) - (high - value)) <= 0.2 * half:
        return format_uncertain(value, half)
    k = rounding_exponent(half)
    return (f"{_fixed(round(value / 10.0**k) * 10.0**k, -k)} "
            f"({_fixed(round(low / 10.0**k) * 10.0**k, -k)} … {_fixed(round(high / 10.0**k) * 10.0**k, -k)})")
