"""C source of the streaming compensator (and the forward model), from the package's one C form.

``c/dhcvt_compensator.c`` is the compensator in C99, configured at run time (every family and
inverse; the target's control step links it and configures it from a packed layout).
:func:`generate_c` writes it out under a prefix with one model's parameters as ``static const
double`` arrays (:func:`compensator_arrays`): a header and a C99 source file with no dynamic
allocation, the state a struct the caller owns, and the functions ``<prefix>_init``,
``<prefix>_reset``, ``<prefix>_step`` (target → command, the compensator) and
``<prefix>_forward_step`` (input → modelled output). The arithmetic mirrors the compiled Python
kernels of :mod:`hysteresis.play` operation by operation, and constants are written with Python's
round-trip ``repr``, so the C output matches the Python compensator to rounding (the tests
require ≤ 1e-12). Compile without floating-point contraction
(``-ffp-contract=off``: GCC ignores ``#pragma STDC FP_CONTRACT``, so the flag is needed) and without
``-ffast-math``.
"""

from __future__ import annotations

import math
import os
import re
from typing import TypedDict, Unpack

import numpy as np

from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.hysteresis.inverse import (
    BracketingInverse,
    InverseGeneralizedPI,
    InverseModel,
    InversePrandtlIshlinskii,
)

from .generalized_parameters import GeneralizedPIParameters

__all__ = ["compensator_arrays", "generate_c", "runtime_sources", "write_c"]


def _lit(v: float) -> str:
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    if not math.isfinite(v):
        raise InvalidParameterError(f"C export: non-finite constant {v!r}")
    return repr(float(v))


def _array(name: str, values: np.ndarray) -> str:
    body = ", ".join(_lit(float(v)) for v in values)
    return f"static const double {name}[{len(values)}] = {{{body}}};\n"


#: The families' codes in the packed form (``DHCVT_FAMILY_*`` of the target's layout).
FAMILY_CLASSICAL_PI, FAMILY_MODIFIED_PI, FAMILY_GENERALIZED_PI, FAMILY_KP_PREISACH = 1, 2, 3, 4
#: The inverses' codes (``DHCVT_INV_*`` of ``c/dhcvt_compensator.h``).
INV_ANALYTIC_PI, INV_ANALYTIC_GPI, INV_BRACKETING = 1, 2, 3


class CompensatorArrays(TypedDict):
    """The run-time configuration of ``c/dhcvt_compensator.c`` (:func:`compensator_arrays`)."""

    family: int
    inverse: int
    scalars: np.ndarray
    P: np.ndarray
    Q: np.ndarray | None
    E: np.ndarray | None


def compensator_arrays(inverse: InverseModel) -> CompensatorArrays:
    """The run-time configuration of ``c/dhcvt_compensator.c`` for an inverse.

    Returns ``family``, ``inverse`` (codes above), ``scalars`` (offset, input low, input high,
    tolerance, slope_ref, v_lo, v_hi, 0), ``P`` (8, n) the forward model's channels, ``Q`` (4, n)
    for the analytic inverses else None, ``E`` (10,) for the generalized PI else None.
    """
    from .parameters import ModifiedPIParameters, PIParameters
    from .preisach_parameters import KPParameters

    fwd = inverse.forward
    if isinstance(fwd, GeneralizedPIParameters):
        family = FAMILY_GENERALIZED_PI
    elif isinstance(fwd, ModifiedPIParameters):
        family = FAMILY_MODIFIED_PI
    elif isinstance(fwd, KPParameters):
        family = FAMILY_KP_PREISACH
    elif isinstance(fwd, PIParameters):
        family = FAMILY_CLASSICAL_PI
    else:
        raise InvalidParameterError(f"inverse: model {type(fwd).__name__} has no C form")
    lo, hi = inverse.valid_input_range
    scalars = np.zeros(8)
    scalars[0:3] = float(fwd.offset), lo, hi
    Q = None
    if isinstance(inverse, InversePrandtlIshlinskii):
        kind, Q = INV_ANALYTIC_PI, np.ascontiguousarray(inverse._Q, dtype=float)
    elif isinstance(inverse, InverseGeneralizedPI):
        kind, Q = INV_ANALYTIC_GPI, np.ascontiguousarray(inverse._Q, dtype=float)
        scalars[5:7] = inverse._v_range
    elif isinstance(inverse, BracketingInverse):
        kind = INV_BRACKETING
        scalars[3:5] = inverse.tolerance, inverse._slope_ref
    else:
        raise InvalidParameterError(f"inverse: {type(inverse).__name__} has no C form")
    E = None
    if isinstance(fwd, GeneralizedPIParameters):  # family FAMILY_GENERALIZED_PI
        E = np.ascontiguousarray(fwd.envelope_array(), dtype=float)
    return {"family": family, "inverse": kind, "scalars": scalars,
            "P": np.ascontiguousarray(fwd.channels(), dtype=float), "Q": Q, "E": E}


def runtime_sources() -> dict[str, str]:
    """``dhcvt_compensator.h`` and ``.c``: the run-time configured C compensator (``c/``)."""
    from importlib import resources

    folder = resources.files("dhcvt.hysteresis") / "c"
    return {name: (folder / name).read_text(encoding="utf-8") for name in ("dhcvt_compensator.h", "dhcvt_compensator.c")}


def _renamed(text: str, p: str, P: str) -> str:
    """The runtime source with its public names under the export's prefix (several exports link together)."""
    text = text.replace("DHCVT_COMPENSATOR_H", f"{P}_RT_H").replace("DHCVT_COMP_MAX_CHANNELS", f"{P}_N_STATE")
    return text.replace("DHCVT_INV_", f"{P}_INV_").replace("dhcvt_comp_", f"{p}_rt_")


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
    arrays = compensator_arrays(inverse)
    P_ch = arrays["P"]
    n = P_ch.shape[1]
    lo, hi = inverse.valid_input_range
    u0 = 0.5 * (lo + hi) if initial_input is None else float(initial_input)
    rt = runtime_sources()
    rt_h = _renamed(rt["dhcvt_compensator.h"], p, P)
    rt_c = _renamed(rt["dhcvt_compensator.c"], p, P).replace('#include "dhcvt_compensator.h"\n', "")
    header = f"""/* Generated by dhcvt (hysteresis.codegen): {inverse.kind} hysteresis compensator.
 * step():         target {output_name} -> command {input_name}, clamped to [{lo!r}, {hi!r}]
 * forward_step(): {input_name} -> modelled {output_name}
 * The compensator is the run-time configured C of dhcvt (hysteresis/c/dhcvt_compensator.c, the
 * form the target's control step runs), here with this model's parameters as static const
 * arrays. No dynamic allocation; the caller owns the state. Not thread-safe per state object.
 */
#ifndef {P}_H
#define {P}_H

#define {P}_N_STATE {n}
{rt_h}
typedef {p}_rt_state {p}_state; /* z: forward model play outputs ({input_name} units); u_prev; clamped */

void {p}_init({p}_state *s);
void {p}_reset({p}_state *s, double input_value);
double {p}_step({p}_state *s, double target);
double {p}_forward_step({p}_state *s, double input);

#endif /* {P}_H */
"""
    sc = arrays["scalars"]
    defs = [_array(f"{p}_P", P_ch.ravel())]
    q_ref = e_ref = "NULL"
    if arrays["Q"] is not None:
        defs.append(_array(f"{p}_Q", arrays["Q"].ravel()))
        q_ref = f"{p}_Q"
    if arrays["E"] is not None:
        defs.append(_array(f"{p}_E", arrays["E"].ravel()))
        e_ref = f"{p}_E"
    generalized = 1 if arrays["family"] == FAMILY_GENERALIZED_PI else 0
    config = (f"static const {p}_rt_config {p}_config = {{{arrays['inverse']}, {n}, {generalized}, {p}_P, {q_ref}, "
              f"{e_ref}, {', '.join(_lit(float(v)) for v in sc[:7])}}};\n")
    wrappers = f"""
void {p}_reset({p}_state *s, double input_value) {{ {p}_rt_reset(&{p}_config, s, input_value); }}
void {p}_init({p}_state *s) {{ {p}_rt_reset(&{p}_config, s, {_lit(u0)}); }}
double {p}_step({p}_state *s, double target) {{ return {p}_rt_step(&{p}_config, s, target); }}
double {p}_forward_step({p}_state *s, double u) {{ return {p}_rt_forward_step(&{p}_config, s, u); }}
"""
    source = (
        f"/* Generated by dhcvt (hysteresis.codegen). Compile with -ffp-contract=off, no -ffast-math. */\n"
        f"#include <math.h>\n#include <stddef.h>\n#include \"{p}.h\"\n\n"
        + "".join(defs) + config + rt_c + wrappers
    )
    return {f"{p}.h": header, f"{p}.c": source}


class _COptions(TypedDict, total=False):
    """The keyword arguments of :func:`generate_c` (its defaults apply to those left out)."""

    prefix: str
    initial_input: float | None
    input_name: str
    output_name: str


def write_c(
    directory: str | os.PathLike[str], inverse: InverseModel, **kwargs: Unpack[_COptions]
) -> list[str]:
    """Write :func:`generate_c`'s files into ``directory`` (created if needed); return paths."""
    os.makedirs(directory, exist_ok=True)
    paths = []
    for name, text in generate_c(inverse, **kwargs).items():
        path = os.path.join(os.fspath(directory), name)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
        paths.append(path)
    return paths
