"""Generated C compensator: compiles with the system compiler and matches Python (<= 1e-12)."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from dhcvt import hysteresis as H
from dhcvt.hysteresis.parameters import ModifiedPIParameters, PIParameters

CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler on this machine")

HARNESS = r"""
#include <stdio.h>
#include "{p}.h"
int main(void)
{{
    {p}_state s;
    double v;
    char mode;
    {p}_init(&s);
    while (scanf(" %c %lf", &mode, &v) == 2) {{
        if (mode == 'r') {{ {p}_reset(&s, v); continue; }}
        if (mode == 's') {{ double u = {p}_step(&s, v); printf("%.17g %d\n", u, s.clamped); }}
        if (mode == 'f') {{ printf("%.17g 0\n", {p}_forward_step(&s, v)); }}
    }}
    return 0;
}}
"""


def build(tmp_path, inverse, prefix="comp"):
    H.write_c(tmp_path, inverse, prefix=prefix)
    (tmp_path / "main.c").write_text(HARNESS.format(p=prefix))
    exe = tmp_path / "harness"
    subprocess.run(
        [CC, "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Werror", "-o", str(exe), str(tmp_path / "main.c"), str(tmp_path / f"{prefix}.c"), "-lm"],
        check=True, capture_output=True,
    )
    return exe


def run_c(exe, commands):
    text = "\n".join(f"{m} {v!r}" for m, v in commands) + "\n"
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout.split("\n")
    rows = [line.split() for line in out if line.strip()]
    return np.array([float(r[0]) for r in rows]), np.array([int(r[1]) for r in rows])


def models(rng):
    pi = PIParameters(thresholds=(0.0, 0.3, 0.7, 1.1), weights=(0.9, 0.4, 0.25, 0.1), offset=0.2)
    mpi = ModifiedPIParameters(
        slope_breakpoints=(-1.0, 0.0, 1.0),
        slopes=(2.0, 2.2, 2.4, 2.6),
        density_knots=(-1.5, 0.0, 1.5),
        thresholds=(0.2, 0.5, 0.9),
        weights=((0.1, 0.2, 0.05), (0.2, 0.1, 0.1), (0.3, 0.2, 0.1)),
        offset=-0.3,
    )
    mpi.check_invertible()
    return [H.InversePrandtlIshlinskii.from_forward(pi, (-2.5, 2.5)), H.BracketingInverse.from_forward(mpi, (-2.5, 2.5))]


@needs_cc
@pytest.mark.parametrize("which", [0, 1], ids=["analytic-pi", "bracketing-modified-pi"])
def test_c_compensator_matches_python(tmp_path, rng, which):
    inverse = models(rng)[which]
    exe = build(tmp_path, inverse)
    # random targets, some beyond the reachable range so the clamp is exercised
    targets = np.cumsum(rng.normal(0, 0.3, 3000))
    targets = 7.0 * np.sin(targets)
    comp = inverse.compensator()
    py_u, py_clamped = comp.apply(targets, return_clamped=True)
    c_u, c_clamped = run_c(exe, [("s", float(t)) for t in targets])
    assert np.max(np.abs(c_u - py_u)) <= 1e-12
    np.testing.assert_array_equal(c_clamped.astype(bool), py_clamped)
    assert py_clamped.any() and not py_clamped.all()


@needs_cc
@pytest.mark.parametrize("which", [0, 1], ids=["pi", "modified-pi"])
def test_c_forward_and_reset_match_python(tmp_path, rng, which):
    inverse = models(rng)[which]
    exe = build(tmp_path, inverse, prefix="fwd_model")
    u = np.clip(np.cumsum(rng.normal(0, 0.2, 2000)), -2.5, 2.5)
    c_y, _ = run_c(exe, [("r", float(u[0]))] + [("f", float(v)) for v in u])
    fwd = inverse.forward
    py_y = fwd.evaluate(u, fwd.virgin_state(u[0]))
    assert np.max(np.abs(c_y - py_y)) <= 1e-12


def test_generated_source_has_no_dynamic_allocation(rng):
    for inverse in models(rng):
        files = H.generate_c(inverse, prefix="x")
        assert set(files) == {"x.h", "x.c"}
        src = files["x.c"]
        for word in ("malloc", "calloc", "realloc", "free("):
            assert word not in src
        assert "x_state" in files["x.h"] and "x_step" in files["x.h"] and "x_reset" in files["x.h"] and "x_init" in files["x.h"]


def test_generator_rejects_bad_prefix(rng):
    with pytest.raises(H.InvalidParameterError, match="prefix"):
        H.generate_c(models(rng)[0], prefix="1bad-name")
