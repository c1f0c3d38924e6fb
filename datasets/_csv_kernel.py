"""Compiled CSV formatting of dataset rows, text identical to the ``%`` template of the format.

:class:`acquisition.dataset_writer.DatasetWriter` formats each flush block here (one compiled
call instead of one C ``%`` conversion per value). The text is the same as
``ident.dataset.row_template(columns) % row``, character for character:

* floats as C's ``%.12g``: the 12 significant digits are the value times ``10**k`` rounded to
  nearest, computed in double-double arithmetic (Dekker's exact product with a double-double
  table of powers of ten built from exact rationals), so the rounding decision is exact except
  within 1e-9 of a tie, where the kernel gives up; then ``%g``'s rules (fixed notation for
  decimal exponents −4 … 11, else ``d.ddde±XX``; trailing zeros removed; ``-0`` kept);
* counts as decimal integers (``%d``) when they are integral and below 2**53;
* ``t_s`` as the text the caller gives (``%s``, Python's shortest repr).

Anything else (non-finite, a near-tie, a non-integral or huge count) makes :func:`format_block` return a negative value and the caller uses the ``%``
template for the block. References: C11 §7.21.6.1 (``%g``); Dekker (1971), "A floating-point
technique for extending the available precision", Numer. Math. 18 (exact product).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from fractions import Fraction
from typing import Any
import numpy as np
from numba import njit

#: Range of k in the table of powers of ten (every finite nonzero double needs k in it).
_K_MIN, _K_MAX = -300, 340
#: Powers of ten beyond [-275, 295] are stored scaled by 2**∓256 (and the value by 2**±256,
#: exactly), so that no table entry or scaled value overflows in Dekker's split.
_K_SAFE_MIN, _K_SAFE_MAX, _SCALE_BITS = -275, 295, 256
#: Largest count written by the kernel (integers up to 2**53 are exact in a float64).
_COUNT_MAX = 9007199254740992.0


def _pow10_table() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """10**k·2**(−s) for k in [_K_MIN, _K_MAX] as double-doubles (hi + lo) from exact
    rationals, and the factor 2**s by which the value is scaled (s = 0, ±256)."""
    n = _K_MAX - _K_MIN + 1
    hi, lo, scale = np.empty(n), np.empty(n), np.empty(n)
    for i, k in enumerate(range(_K_MIN, _K_MAX + 1)):
        s = _SCALE_BITS if k > _K_SAFE_MAX else (-_SCALE_BITS if k < _K_SAFE_MIN else 0)
        exact = Fraction(10) ** k / Fraction(2) ** s
        hi[i] = float(exact)
        lo[i] = float(exact - Fraction(hi[i]))
        scale[i] = math.ldexp(1.0, s)
    return hi, lo, scale


POW10_HI, POW10_LO, POW10_SCALE = _pow10_table()
#: ASCII of "00", "01", …, "99" (two digits per table entry).
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode("ascii"), dtype=np.uint8).copy()


@njit(cache=True)
def _two_prod(a, b):
    """Dekker's exact product: p + e == a·b exactly (no overflow in the splits)."""
    p = a * b
    c = 134217729.0 * a; ah = c - (c - a); al = a - ah
    c = 134217729.0 * b; bh = c - (c - b); bl = b - bh
    e = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, e

@njit(cache=True)
def _digits12(ax, E, hi, lo, scale):
    """(D, ok): D = ax·10**(11−E) rounded to the nearest integer; ok is False within 1e-9 of a
    tie (the double-double product is good to ~1e-20 there, but the kernel does not decide)."""
    k = 11 - E
    i = k - _K_MIN
    if i < 0 or i >= hi.shape[0]:
        return 0, False
    a = ax * scale[i]  # exact: a power of two, and the result is a normal double
    p, e = _two_prod(a, hi[i])
    e += a * lo[i]
    n = math.floor(p)
    frac = (p - n) + e
    if frac < 0.0:
        n -= 1.0; frac += 1.0
    elif frac >= 1.0:
        n += 1.0; frac -= 1.0
    if not abs(frac - 0.5) >= 1e-9:  # near a tie, or NaN from an overflow: not decidable here
        return 0, False
    d = np.int64(n)
    if frac > 0.5:
        d += 1
    return d, True

@njit(cache=True)
def _put_uint(out, pos, v):
    """Write the decimal digits of the int ``v >= 0`` at ``out[pos:]``; return the new pos."""
    n = 1
    w = v // 10
    while w > 0:
        n += 1
        w //= 10
    for j in range(n - 1, -1, -1):
        out[pos + j] = 48 + v % 10
        v //= 10
    return pos + n

@njit(cache=True)
def format_g12(out, pos, x, hi, lo, scale, dig):
    """Write ``x`` as C's ``%.12g`` at ``out[pos:]``; return the new pos, or −1 when the value
    must go through the template (non-finite, near a tie).

    ``dig`` is a scratch array of 12 uint8. %g (C11 7.21.6.1): with P = 12 significant digits
    and X the decimal exponent of the *rounded* value, fixed notation with P − 1 − X decimals if
    −4 ≤ X < P, else d.ddde±XX (at least two exponent digits); trailing zeros and a trailing
    decimal point removed.
    """
    if x != x or x - x != 0.0:
        return -1
    if x == 0.0:
        if math.copysign(1.0, x) < 0:
            out[pos] = 45; pos += 1
        out[pos] = 48
        return pos + 1
    ax = abs(x)
    E = int(math.floor(math.log10(ax)))
    d, ok = _digits12(ax, E, hi, lo, scale)
    if not ok:
        return -1
    if d >= 1000000000000:
        E += 1
        d, ok = _digits12(ax, E, hi, lo, scale)
        if not ok:
            return -1
    elif d < 100000000000:
        E -= 1
        d, ok = _digits12(ax, E, hi, lo, scale)
        if not ok:
            return -1
    if d >= 1000000000000 or d < 100000000000:
        return -1
    # the 12 digits, two at a time from a table of "00" … "99" (d < 10**12, positive)
    for half in range(2):
        x6 = d % 1000000 if half == 0 else d // 1000000
        base = 10 if half == 0 else 4
        for j in range(3):
            q = x6 // 100
            r = x6 - q * 100
            dig[base - 2 * j] = _PAIRS[2 * r]
            dig[base - 2 * j + 1] = _PAIRS[2 * r + 1]
            x6 = q
    nd = 12
    while nd > 1 and dig[nd - 1] == 48:
        nd -= 1
    if x < 0:
        out[pos] = 45; pos += 1
    if -4 <= E < 12:
        if E >= 0:
            for j in range(E + 1):
                out[pos] = dig[j] if j < nd else 48; pos += 1
            if nd > E + 1:
                out[pos] = 46; pos += 1
                for j in range(E + 1, nd):
                    out[pos] = dig[j]; pos += 1
        else:
            out[pos] = 48; out[pos + 1] = 46; pos += 2
            for j in range(-E - 1):
                out[pos] = 48; pos += 1
            for j in range(nd):
                out[pos] = dig[j]; pos += 1
    else:
        out[pos] = dig[0]; pos += 1
        if nd > 1:
            out[pos] = 46; pos += 1
            for j in range(1, nd):
                out[pos] = dig[j]; pos += 1
        out[pos] = 101; pos += 1
        ee = E
        if ee < 0:
            out[pos] = 45; ee = -ee
        else:
            out[pos] = 43
        pos += 1
        if ee < 10:
            out[pos] = 48; pos += 1
        pos = _put_uint(out, pos, ee)
    return pos

@njit(cache=True)
def format_block(values, kinds, t_text, t_offsets, hi, lo, scale, out):
    """Write the CSV lines of ``values`` (n rows × m columns, float64) into ``out`` (uint8).

    ``kinds[c]``: 0 = text given in ``t_text[t_offsets[r]:t_offsets[r + 1]]`` (``t_s``),
    1 = count (``%d``), 2 = float (``%.12g``). Returns the number of bytes written, or
    −1 − r when row r holds a value the kernel does not write (then nothing is usable).
    """
    pos = 0
    dig = np.empty(12, np.uint8)  # scratch: the 12 significant digits
    n, m = values.shape
    for r in range(n):
        for c in range(m):
            if c > 0:
                out[pos] = 44; pos += 1
            kind = kinds[c]
            v = values[r, c]
            if kind == 0:
                for j in range(t_offsets[r], t_offsets[r + 1]):
                    out[pos] = t_text[j]; pos += 1
            elif kind == 1:
                if not (v >= 0.0 and v < _COUNT_MAX) or v != math.floor(v):
                    return -1 - r
                pos = _put_uint(out, pos, np.int64(v))
            else:
                pos = format_g12(out, pos, v, hi, lo, scale, dig)
                if pos < 0:
                    return -1 - r
        out[pos] = 10; pos += 1
    return pos


KIND_TEXT, KIND_COUNT, KIND_FLOAT = 0, 1, 2
_CELL_KINDS = {"%s": KIND_TEXT, "%d": KIND_COUNT, "%.12g": KIND_FLOAT}


def column_kinds(template: str) -> np.ndarray | None:
    """Kinds of the cells of a row template (``ident.dataset.row_template``), or None when the
    template is not one this kernel reproduces (only the first cell may be ``%s``)."""
    cells = template.rstrip("\n").split(",")
    if not template.endswith("\n") or any(c not in _CELL_KINDS for c in cells):
        return None
    kinds = np.array([_CELL_KINDS[c] for c in cells], dtype=np.int64)
    if (kinds[1:] == KIND_TEXT).any():
        return None
    return kinds


def format_rows(rows: Sequence[tuple[Any, ...]], kinds: np.ndarray) -> bytes | None:
    """CSV bytes of ``rows``, the same text as the row template, or None.

    Parameters
    ----------
    rows : sequence of tuple
        Rows in column order (as buffered by the writer).
    kinds : numpy.ndarray
        From :func:`column_kinds` of the writer's template.

    Returns
    -------
    bytes or None
        None when some value needs the template (not a number, non-finite, a near-tie, a
        non-integral, negative or huge count).
    """
    try:
        values = np.array(rows, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        return None
    if values.ndim != 2 or values.shape[1] != kinds.shape[0]:
        return None
    if kinds[0] == KIND_TEXT:
        texts = [str(row[0]) for row in rows]
        t_text = "".join(texts).encode("ascii", "replace")
        if len(t_text) != sum(map(len, texts)):
            return None
        offsets = np.zeros(len(rows) + 1, dtype=np.int64)
        np.cumsum(np.fromiter(map(len, texts), dtype=np.int64, count=len(texts)), out=offsets[1:])
        t_bytes = np.frombuffer(t_text, dtype=np.uint8)
    else:
        t_bytes = np.zeros(0, dtype=np.uint8)
        offsets = np.zeros(len(rows) + 1, dtype=np.int64)
    out = np.empty(values.shape[0] * (values.shape[1] * 21 + 1) + t_bytes.shape[0], dtype=np.uint8)
    n = format_block(values, kinds, t_bytes, offsets, POW10_HI, POW10_LO, POW10_SCALE, out)
    if n < 0:
        return None
    return out[:n].tobytes()


__all__ = ["KIND_COUNT", "KIND_FLOAT", "KIND_TEXT", "column_kinds", "format_block", "format_g12", "format_rows"]
