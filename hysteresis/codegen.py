"""C source generator for the streaming compensator (and the forward model).

:func:`generate_c` returns a header and a C99 source file with no dynamic allocation: the
parameters are ``static const double`` arrays, the state is a struct the caller owns, and the
functions are ``<prefix>_init``, ``<prefix>_reset``, ``<prefix>_step`` (target → command, the
compensator) and ``<prefix>_forward_step`` (input → modelled output). The arithmetic mirrors the
compiled Python kernels of :mod:`hysteresis.play` operation by operation, and constants are
written with Python's round-trip ``repr``, so the C output matches the Python compensator to
rounding (the tests require ≤ 1e-12). Compile without floating-point contraction
(``-ffp-contract=off``: GCC ignores ``#pragma STDC FP_CONTRACT``, so the flag is needed) and without
``-ffast-math``.
"""

from __future__ import annotations

import math
import os
import re

import numpy as np

from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.hysteresis.inverse import (
    BracketingInverse,
    InverseGeneralizedPI,
    InverseModel,
    InversePrandtlIshlinskii,
)

from .generalized_parameters import GeneralizedPIParameters

__all__ = ["generate_c", "write_c"]


def _lit(v: float) -> str:
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    if not math.isfinite(v):
        raise InvalidParameterError(f"C export: non-finite constant {v!r}")
    return repr(float(v))


def _array(name: str, values: np.ndarray) -> str:
    body = ", ".join(_lit(float(v)) for v in values)
    return f"static const double {name}[{len(values)}] = {{{body}}};\n"


_COMMON = """
static double {p}_play(double x, double r, double z)
{{
    double a = x + r;
    double b;
    if (z < a) a = z;
    b = x - r;
    if (a > b) return a;
    return b;
}}

static double {p}_clip(double u, double lo, double hi)
{{
    if (u < lo) return lo;
    if (u > hi) return hi;
    return u;
}}

static double {p}_hat(double u, double a, double p, double b)
{{
    if (u <= p) {{
        if (a == -INFINITY) return 1.0;
        if (u <= a) return 0.0;
        return (u - a) / (p - a);
    }}
    if (b == INFINITY) return 1.0;
    if (u >= b) return 0.0;
    return (b - u) / (b - p);
}}

static double {p}_value(int c, double u, double zc)
{{
    return (zc - {p}_kappa[c] * u) * {p}_hat(u, {p}_hat_lo[c], {p}_hat_pk[c], {p}_hat_hi[c]);
}}

void {p}_reset({p}_state *s, double input_value)
{{
    int c;
    double u0 = {p}_clip(input_value, {P}_INPUT_MIN, {P}_INPUT_MAX);
    for (c = 0; c < {P}_N_STATE; ++c) s->z[c] = {p}_clip(u0, {p}_lo[c] + {p}_r[c], {p}_hi[c] - {p}_r[c]);
    s->u_prev = u0;
    s->clamped = 0;
}}

void {p}_init({p}_state *s)
{{
    {p}_reset(s, {P}_INITIAL_INPUT);
}}

double {p}_forward_step({p}_state *s, double u)
{{
    int c;
    double sum = 0.0;
    for (c = 0; c < {P}_N_STATE; ++c) {{
        double x = {p}_clip(u, {p}_lo[c], {p}_hi[c]);
        double zc = {p}_play(x, {p}_r[c], s->z[c]);
        s->z[c] = zc;
        sum += {p}_w[c] * {p}_value(c, u, zc);
    }}
    s->u_prev = u;
    return {p}_offset + sum;
}}
"""

_ANALYTIC = """
double {p}_step({p}_state *s, double target)
{{
    /* analytic inverse PI from the forward play states (Kuhnen 2003) */
    double after[{P}_N_STATE];
    double v = target - {p}_offset;
    double s_after = 0.0, W = 0.0, u = 0.0;
    int i;
    for (i = {P}_N_STATE - 1; i >= 0; --i) {{
        after[i] = s_after;
        s_after += {p}_w[i] * s->z[i];
    }}
    for (i = 0; i < {P}_N_STATE; ++i) {{
        double zi_inv;
        W += {p}_w[i];
        zi_inv = W * s->z[i] + after[i];
        u += {p}_inv_w[i] * {p}_play(v, {p}_inv_r[i], zi_inv);
    }}
    s->clamped = 0;
    if (u < {P}_INPUT_MIN) {{ u = {P}_INPUT_MIN; s->clamped = 1; }}
    else if (u > {P}_INPUT_MAX) {{ u = {P}_INPUT_MAX; s->clamped = 1; }}
    for (i = 0; i < {P}_N_STATE; ++i) s->z[i] = {p}_play(u, {p}_r[i], s->z[i]);
    return u;
}}
"""

_BRACKET_NEXT = """
static double {p}_next_output(const {p}_state *s, double u)
{{
    /* consecutive channels with the same hat share one evaluation of it */
    int c;
    double sum = 0.0, ha = NAN, hp = NAN, hb = NAN, h = 1.0;
    for (c = 0; c < {P}_N_STATE; ++c) {{
        double x = {p}_clip(u, {p}_lo[c], {p}_hi[c]);
        double zc = {p}_play(x, {p}_r[c], s->z[c]);
        if ({p}_hat_lo[c] != ha || {p}_hat_pk[c] != hp || {p}_hat_hi[c] != hb) {{
            ha = {p}_hat_lo[c]; hp = {p}_hat_pk[c]; hb = {p}_hat_hi[c];
            h = {p}_hat(u, ha, hp, hb);
        }}
        sum += {p}_w[c] * ((zc - {p}_kappa[c] * u) * h);
    }}
    return {p}_offset + sum;
}}

"""

_BRACKET_SOLVER = """
static double {p}_illinois(const {p}_state *s, double target, double a, double fa, double b, double fb)
{{
    const double tol = {P}_TOLERANCE;
    double c, fc;
    int side = 0, it;
    for (it = 0; it < 200; ++it) {{
        c = (a * fb - b * fa) / (fb - fa);
        if (!(c > a && c < b)) {{
            c = 0.5 * (a + b);
            if (!(c > a && c < b)) break;
        }}
        fc = {p}_next_output(s, c) - target;
        if (fc == 0.0 || fabs(fc) <= tol) return c;
        if (fc < 0.0) {{
            a = c; fa = fc;
            if (side == -1) fb *= 0.5;
            side = -1;
        }} else {{
            b = c; fb = fc;
            if (side == 1) fa *= 0.5;
            side = 1;
        }}
    }}
    if (-fa <= fb) return a;
    return b;
}}

static double {p}_solve({p}_state *s, double target)
{{
    /* bracket grown from the previous command (if known), then Illinois regula falsi on the
       strictly increasing next-step map; mirrors hysteresis.play._bracket_solve */
    const double tol = {P}_TOLERANCE;
    double u_prev = s->u_prev, a, fa, b, fb, h, f0, f_lo, f_hi;
    if (u_prev == u_prev && u_prev >= {P}_INPUT_MIN && u_prev <= {P}_INPUT_MAX) {{
        f0 = {p}_next_output(s, u_prev) - target;
        if (f0 == 0.0) {{ s->clamped = 0; return u_prev; }}
        h = fabs(f0) / {P}_SLOPE_REF;
        a = u_prev; fa = f0;
        if (f0 < 0.0) {{
            for (;;) {{
                b = a + h;
                if (b >= {P}_INPUT_MAX) b = {P}_INPUT_MAX;
                fb = {p}_next_output(s, b) - target;
                if (fb >= 0.0) break;
                if (b == {P}_INPUT_MAX) {{ s->clamped = -fb > tol; return {P}_INPUT_MAX; }}
                a = b; fa = fb;
                h *= 4.0;
            }}
            s->clamped = 0;
            if (fb == 0.0) return b;
            return {p}_illinois(s, target, a, fa, b, fb);
        }}
        b = a; fb = fa;
        for (;;) {{
            a = b - h;
            if (a <= {P}_INPUT_MIN) a = {P}_INPUT_MIN;
            fa = {p}_next_output(s, a) - target;
            if (fa <= 0.0) break;
            if (a == {P}_INPUT_MIN) {{ s->clamped = fa > tol; return {P}_INPUT_MIN; }}
            b = a; fb = fa;
            h *= 4.0;
        }}
        s->clamped = 0;
        if (fa == 0.0) return a;
        return {p}_illinois(s, target, a, fa, b, fb);
    }}
    f_lo = {p}_next_output(s, {P}_INPUT_MIN) - target;
    if (f_lo >= 0.0) {{ s->clamped = f_lo > tol; return {P}_INPUT_MIN; }}
    f_hi = {p}_next_output(s, {P}_INPUT_MAX) - target;
    if (f_hi <= 0.0) {{ s->clamped = -f_hi > tol; return {P}_INPUT_MAX; }}
    s->clamped = 0;
    return {p}_illinois(s, target, {P}_INPUT_MIN, f_lo, {P}_INPUT_MAX, f_hi);
}}

"""

_BRACKET_STEP = """
double {p}_step({p}_state *s, double target)
{{
    int c;
    double u = {p}_solve(s, target);
    for (c = 0; c < {P}_N_STATE; ++c) {{
        double x = {p}_clip(u, {p}_lo[c], {p}_hi[c]);
        s->z[c] = {p}_play(x, {p}_r[c], s->z[c]);
    }}
    s->u_prev = u;
    return u;
}}
"""



_GPI_COMMON = """
static double {p}_envelope(double u, const double *e)
{{
    /* a0 tanh(a1 u + a2) + a3 (a0 != 0, Al Janaideh, Rakheja & Su 2011), else a3 + a4 u */
    if (e[0] != 0.0) return e[0] * tanh(e[1] * u + e[2]) + e[3];
    return e[3] + e[4] * u;
}}

static double {p}_gplay(double gl, double gr, double r, double z)
{{
    /* generalized play: max(gamma_l(u) - r, min(gamma_r(u) + r, z)) */
    double a = gr + r;
    double b;
    if (z < a) a = z;
    b = gl - r;
    if (a > b) return a;
    return b;
}}

void {p}_reset({p}_state *s, double input_value)
{{
    int c;
    double u0 = input_value, gl, gr, m;
    if (u0 < {P}_INPUT_MIN) u0 = {P}_INPUT_MIN;
    if (u0 > {P}_INPUT_MAX) u0 = {P}_INPUT_MAX;
    gl = {p}_envelope(u0, {p}_env_l);
    gr = {p}_envelope(u0, {p}_env_r);
    m = 0.5 * (gl + gr);
    s->z[0] = m;
    for (c = 1; c < {P}_N_STATE; ++c) s->z[c] = {p}_gplay(gl, gr, {p}_r[c], m);
    s->u_prev = u0;
    s->clamped = 0;
}}

void {p}_init({p}_state *s)
{{
    {p}_reset(s, {P}_INITIAL_INPUT);
}}

double {p}_forward_step({p}_state *s, double u)
{{
    int c;
    double gl = {p}_envelope(u, {p}_env_l), gr = {p}_envelope(u, {p}_env_r), sum;
    s->z[0] = 0.5 * (gl + gr);
    sum = {p}_w[0] * s->z[0];
    for (c = 1; c < {P}_N_STATE; ++c) {{
        double zc = {p}_gplay(gl, gr, {p}_r[c], s->z[c]);
        s->z[c] = zc;
        sum += {p}_w[c] * zc;
    }}
    s->u_prev = u;
    return {p}_offset + sum;
}}
"""

_GPI_ANALYTIC = """
static double {p}_play(double x, double r, double z)
{{
    double a = x + r;
    double b;
    if (z < a) a = z;
    b = x - r;
    if (a > b) return a;
    return b;
}}

static double {p}_envelope_inverse(double v, const double *e)
{{
    if (e[0] != 0.0) return (atanh((v - e[3]) / e[0]) - e[2]) / e[1];
    return (v - e[3]) / e[4];
}}

double {p}_step({p}_state *s, double target)
{{
    /* symmetric generalized PI: u = gamma^-1(PI^-1[y]) (Al Janaideh, Rakheja & Su 2011),
       the inverse PI from the forward play states (Kuhnen 2003); mirrors
       hysteresis.play._gpi_analytic_solve */
    double after[{P}_N_STATE];
    double y = target - {p}_offset;
    double s_after = 0.0, W = 0.0, v = 0.0, u;
    int i;
    for (i = {P}_N_STATE - 1; i >= 0; --i) {{
        after[i] = s_after;
        s_after += {p}_w[i] * s->z[i];
    }}
    for (i = 0; i < {P}_N_STATE; ++i) {{
        double zi_inv;
        W += {p}_w[i];
        zi_inv = W * s->z[i] + after[i];
        v += {p}_inv_w[i] * {p}_play(y, {p}_inv_r[i], zi_inv);
    }}
    s->clamped = 0;
    if (v < {P}_V_MIN) {{ v = {P}_V_MIN; s->clamped = 1; }}
    else if (v > {P}_V_MAX) {{ v = {P}_V_MAX; s->clamped = 1; }}
    for (i = 0; i < {P}_N_STATE; ++i) s->z[i] = {p}_play(v, {p}_r[i], s->z[i]);
    if (v <= {P}_V_MIN) u = {P}_INPUT_MIN;
    else if (v >= {P}_V_MAX) u = {P}_INPUT_MAX;
    else {{
        u = {p}_envelope_inverse(v, {p}_env_l);
        if (u < {P}_INPUT_MIN) u = {P}_INPUT_MIN;
        else if (u > {P}_INPUT_MAX) u = {P}_INPUT_MAX;
    }}
    s->u_prev = u;
    return u;
}}
"""

_GPI_NEXT = """
static double {p}_next_output(const {p}_state *s, double u)
{{
    int c;
    double gl = {p}_envelope(u, {p}_env_l), gr = {p}_envelope(u, {p}_env_r);
    double sum = {p}_w[0] * (0.5 * (gl + gr));
    for (c = 1; c < {P}_N_STATE; ++c) sum += {p}_w[c] * {p}_gplay(gl, gr, {p}_r[c], s->z[c]);
    return {p}_offset + sum;
}}
"""

_GPI_STEP = """
double {p}_step({p}_state *s, double target)
{{
    int c;
    double u = {p}_solve(s, target);
    double gl = {p}_envelope(u, {p}_env_l), gr = {p}_envelope(u, {p}_env_r);
    s->z[0] = 0.5 * (gl + gr);
    for (c = 1; c < {P}_N_STATE; ++c) s->z[c] = {p}_gplay(gl, gr, {p}_r[c], s->z[c]);
    s->u_prev = u;
    return u;
}}
"""


def generate_c(
    inverse: InverseModel,
    *,
    prefix: str = "dhcvt_comp",
    initial_input: float | None = None,
    input_name: str = "input",
    output_name: str = "output",
) -> dict[str, str]:
    """C source of a compensator: ``{"<prefix>.h": ..., "<prefix>.c": ...}``.

    Parameters
    ----------
    inverse : InversePrandtlIshlinskii, InverseGeneralizedPI or BracketingInverse
        The compensator to export (e.g. ``load_compensator(path).inverse``): any model of the
        package (the KP Preisach model uses the packed play channels; the generalized PI its
        envelopes, C99 ``tanh``/``atanh``).
    prefix : str
        C identifier prefix of every exported symbol and of the file names.
    initial_input : float, optional
        Input at which ``<prefix>_init`` puts the virgin plant (input units); default the
        middle of the valid input range, as :class:`hysteresis.inverse.Compensator`.
    input_name, output_name : str
        Written into the comments (e.g. ``"motor_angle_rad"``).
    """
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", prefix):
        raise InvalidParameterError(f"prefix: expected a C identifier, got {prefix!r}")
    if not isinstance(inverse, (InversePrandtlIshlinskii, InverseGeneralizedPI, BracketingInverse)):
        raise InvalidParameterError(
            f"inverse: expected an InversePrandtlIshlinskii, InverseGeneralizedPI or BracketingInverse, got {type(inverse).__name__}"
        )
    p, P = prefix, prefix.upper()
    fwd = inverse.forward
    ch = fwd.channels()
    lo, hi = inverse.valid_input_range
    u0 = 0.5 * (lo + hi) if initial_input is None else float(initial_input)
    kind = inverse.kind
    header = f"""/* Generated by dhcvt (hysteresis.codegen): {kind} hysteresis compensator.
 * step():         target {output_name} -> command {input_name}, clamped to [{lo!r}, {hi!r}]
 * forward_step(): {input_name} -> modelled {output_name}
 * No dynamic allocation; the caller owns the state. Not thread-safe per state object.
 */
#ifndef {P}_H
#define {P}_H

#define {P}_N_STATE {ch.shape[1]}

typedef struct {{
    double z[{P}_N_STATE]; /* forward model play outputs ({input_name} units) */
    double u_prev;          /* last command (bracketing inverse: where the search starts) */
    int clamped;            /* 1 when the last step clamped the command to the valid range */
}} {p}_state;

void {p}_init({p}_state *s);
void {p}_reset({p}_state *s, double input_value);
double {p}_step({p}_state *s, double target);
double {p}_forward_step({p}_state *s, double input);

#endif /* {P}_H */
"""
    defs = [
        f"#define {P}_INPUT_MIN {_lit(lo)}\n",
        f"#define {P}_INPUT_MAX {_lit(hi)}\n",
        f"#define {P}_INITIAL_INPUT {_lit(u0)}\n",
        f"static const double {p}_offset = {_lit(fwd.offset)};\n",
    ]
    if isinstance(fwd, GeneralizedPIParameters):
        E = fwd.envelope_array()
        defs += [_array(f"{p}_r", ch[2]), _array(f"{p}_w", ch[3]), _array(f"{p}_env_l", E[:5]), _array(f"{p}_env_r", E[5:])]
        common = _GPI_COMMON
        if isinstance(inverse, InverseGeneralizedPI):  # kind "analytic"
            v_lo, v_hi = inverse._v_range
            defs += [
                f"#define {P}_V_MIN {_lit(v_lo)}\n",
                f"#define {P}_V_MAX {_lit(v_hi)}\n",
                _array(f"{p}_inv_r", np.array(inverse.parameters.thresholds)),
                _array(f"{p}_inv_w", np.array(inverse.parameters.weights)),
            ]
            body = _GPI_ANALYTIC
        else:
            assert isinstance(inverse, BracketingInverse)  # kind "bracketing"
            defs += [f"#define {P}_TOLERANCE {_lit(inverse.tolerance)}\n", f"#define {P}_SLOPE_REF {_lit(inverse._slope_ref)}\n"]
            body = _GPI_NEXT + _BRACKET_SOLVER + _GPI_STEP
    else:
        defs += [
            _array(f"{p}_lo", ch[0]),
            _array(f"{p}_hi", ch[1]),
            _array(f"{p}_r", ch[2]),
            _array(f"{p}_w", ch[3]),
            _array(f"{p}_kappa", ch[4]),
            _array(f"{p}_hat_lo", ch[5]),
            _array(f"{p}_hat_pk", ch[6]),
            _array(f"{p}_hat_hi", ch[7]),
        ]
        common = _COMMON
        if isinstance(inverse, InversePrandtlIshlinskii):  # kind "analytic"
            defs.append(_array(f"{p}_inv_r", np.array(inverse.parameters.thresholds)))
            defs.append(_array(f"{p}_inv_w", np.array(inverse.parameters.weights)))
            body = _ANALYTIC
        else:
            assert isinstance(inverse, BracketingInverse)  # kind "bracketing"
            defs.append(f"#define {P}_TOLERANCE {_lit(inverse.tolerance)}\n")
            defs.append(f"#define {P}_SLOPE_REF {_lit(inverse._slope_ref)}\n")
            body = _BRACKET_NEXT + _BRACKET_SOLVER + _BRACKET_STEP
    source = (
        f"/* Generated by dhcvt (hysteresis.codegen). Compile with -ffp-contract=off, no -ffast-math. */\n"
        f"#include <math.h>\n#include \"{p}.h\"\n\n"
        + "".join(defs)
        + common.format(p=p, P=P)
        + body.format(p=p, P=P)
    )
    return {f"{p}.h": header, f"{p}.c": source}


def write_c(directory: str | os.PathLike[str], inverse: InverseModel, **kwargs: object) -> list[str]:
    """Write :func:`generate_c`'s files into ``directory`` (created if needed); return paths."""
    os.makedirs(directory, exist_ok=True)
    paths = []
    for name, text in generate_c(inverse, **kwargs).items():  # type: ignore[arg-type]
        path = os.path.join(os.fspath(directory), name)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
        paths.append(path)
    return paths
