"""Benchmarks of the hysteresis package; one command: ``python benchmarks/bench_hysteresis.py``.

Prints, from measurements taken in this run (ratios, not absolute goals, are what transfer
between machines):

1. PI forward, 600 000 samples x 32 operators: samples*operators per second of the compiled
   kernel, and its ratio to a plain-Python loop (goal >= 50x) and to the generated C
   (goal: within 3x);
2. classical PI fit of 600 000 samples x 32 operators: wall time (goal < 1 s), and the
   modified PI fit for comparison;
3. compensator step latency, Python (goal <= 5 us) and generated C (goal <= 100 ns), for the
   analytic PI inverse (32 operators) and the bracketing inverse of the modified PI;
4. the generalized PI (symmetric: analytic inverse; asymmetric: bracketing) and the KP
   Preisach model (16 and 32 cells per axis): fit time on a 100 000-sample record, forward
   cost per sample and Python / C step latency, each as a ratio to the classical PI measured
   on the same record in the same run.
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from dhcvt import hysteresis as H
from dhcvt.hysteresis.parameters import PIParameters

N_SAMPLES = 600_000
N_OPS = 32

C_HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{p}.h"
static double now(void) {{ struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }}
int main(int argc, char **argv)
{{
    long n = atol(argv[2]), k;
    int mode = argv[3][0];
    double *x = malloc(sizeof(double) * n), acc = 0.0, t0, t1;
    FILE *f = fopen(argv[1], "rb");
    {p}_state s;
    if (!x || !f || fread(x, sizeof(double), n, f) != (size_t)n) return 1;
    fclose(f);
    {p}_init(&s);
    t0 = now();
    if (mode == 'f') for (k = 0; k < n; ++k) acc += {p}_forward_step(&s, x[k]);
    else for (k = 0; k < n; ++k) acc += {p}_step(&s, x[k]);
    t1 = now();
    printf("%.9g %.17g\n", t1 - t0, acc);
    free(x);
    return 0;
}}
"""


def _forward(params, u):
    """The forward model over ``u`` from its virgin state (the state's set-up is timed too)."""
    return params.evaluate(u, params.virgin_state(float(u[0])))


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def python_reference(u, r, w, offset):
    """Plain-Python PI forward (the textbook loop), for the speed ratio."""
    z = [u[0]] * len(r)
    out = []
    for uk in u:
        s = 0.0
        for i in range(len(r)):
            zi = z[i]
            lo, hi = uk - r[i], uk + r[i]
            zi = lo if zi < lo else (hi if zi > hi else zi)
            z[i] = zi
            s += w[i] * zi
        out.append(offset + s)
    return out


def signal(n, rng):
    t = np.linspace(0.0, 1.0, n)
    return -32.5 + 80.0 * (1 - 0.7 * t) * np.sin(2 * np.pi * 40 * t) + 5.0 * np.sin(2 * np.pi * 613 * t) + rng.normal(0, 0.05, n)


def build_c(tmp, inverse, prefix):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    d = os.path.join(tmp, prefix)
    H.write_c(d, inverse, prefix=prefix)
    with open(os.path.join(d, "main.c"), "w") as fh:
        fh.write(C_HARNESS.format(p=prefix))
    exe = os.path.join(d, "bench")
    subprocess.run([cc, "-std=c99", "-O2", "-ffp-contract=off", "-D_POSIX_C_SOURCE=199309L", "-o", exe, os.path.join(d, "main.c"), os.path.join(d, f"{prefix}.c"), "-lm"], check=True)
    return exe


def run_c(exe, data_path, n, mode, repeat=3):
    best = None
    for _ in range(repeat):
        out = subprocess.run([exe, data_path, str(n), mode], capture_output=True, text=True, check=True).stdout.split()
        t = float(out[0])
        best = t if best is None else min(best, t)
    return best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=N_SAMPLES)
    args = parser.parse_args(argv)
    n = args.samples
    rng = np.random.default_rng(12345)
    u = signal(n, rng)
    r = np.concatenate([[0.0], np.linspace(0.5, 40.0, N_OPS - 1)])
    w = np.concatenate([[1.0 / 201.6], rng.uniform(1e-4, 5e-4, N_OPS - 1)])
    pi = PIParameters(thresholds=tuple(r), weights=tuple(w), offset=0.1)
    y = pi.evaluate(u, pi.virgin_state(u[0]))
    print(f"hysteresis benchmarks: {n} samples x {N_OPS} operators (best of 3, this machine, this run)")

    # 1. forward
    P = pi.channels()
    from dhcvt.hysteresis import play as _k

    pi.evaluate(u[:100], pi.virgin_state(u[0]))  # compile/warm
    t_numba = best_of(lambda: _k._forward(u, P, pi.offset, pi.virgin_state(u[0])))
    n_py = min(n, 20_000)
    ul, rl, wl = u[:n_py].tolist(), r.tolist(), w.tolist()
    t_py = best_of(lambda: python_reference(ul, rl, wl, pi.offset), repeat=2) * (n / n_py)
    check = np.max(np.abs(np.array(python_reference(ul[:1000], rl, wl, pi.offset)) - y[:1000]))
    rate = n * N_OPS / t_numba
    print(f"[forward] compiled kernel: {t_numba * 1e3:.1f} ms, {rate / 1e6:.0f} M sample*operators/s")
    print(f"[forward] plain Python (scaled from {n_py} samples): {t_py:.2f} s -> speed-up {t_py / t_numba:.0f}x (goal >= 50x); max |diff| {check:.1e}")

    with tempfile.TemporaryDirectory() as tmp:
        data_path = os.path.join(tmp, "u.bin")
        u.astype("<f8").tofile(data_path)
        inv_pi = H.InversePrandtlIshlinskii.from_forward(pi, (-120.0, 55.0))
        exe_pi = build_c(tmp, inv_pi, "bench_pi")
        if exe_pi is None:
            print("[forward] generated C: skipped (no C compiler)")
        else:
            t_c = run_c(exe_pi, data_path, n, "f")
            print(f"[forward] generated C: {t_c * 1e3:.1f} ms, {n * N_OPS / t_c / 1e6:.0f} M sample*operators/s -> compiled Python / C = {t_numba / t_c:.2f} (goal <= 3)")

        # 2. fit
        H.PrandtlIshlinskii(n_operators=N_OPS, check="ignore").fit(u[:2000], y[:2000])  # warm
        est = H.PrandtlIshlinskii(n_operators=N_OPS, check="ignore")
        t_fit = best_of(lambda: est.fit(u, y), repeat=2)
        print(f"[fit] classical PI, {n} x {N_OPS}: {t_fit:.3f} s (goal < 1 s); with the representability check:", end=" ")
        est_c = H.PrandtlIshlinskii(n_operators=N_OPS, check="warn")
        t_fit_c = best_of(lambda: est_c.fit(u, y), repeat=1)
        print(f"{t_fit_c:.3f} s")
        mpi_est = H.ModifiedPrandtlIshlinskii(check="ignore")
        t_mfit = best_of(lambda: mpi_est.fit(u, y), repeat=1)
        print(f"[fit] modified PI ({mpi_est.n_operators} stops x {mpi_est.n_knots} knots + {mpi_est.n_segments} slopes), {n} samples: {t_mfit:.3f} s")

        # 3. step latency
        targets = y[:200_000]
        comp = inv_pi.compensator(initial_input=float(u[0]))
        step = comp.step
        lst = targets.tolist()

        def loop_steps():
            for v in lst:
                step(v)

        def loop_empty():
            f = float
            for v in lst:
                f(v)

        t_steps = best_of(loop_steps)
        t_empty = best_of(loop_empty)
        print(f"[step] Python, analytic PI inverse ({N_OPS} operators): {t_steps / len(lst) * 1e6:.2f} us per call (goal <= 5 us); "
              f"a bare Python call in the same loop: {t_empty / len(lst) * 1e6:.2f} us")
        mpi = mpi_est.parameters_
        inv_m = H.BracketingInverse.from_forward(mpi, mpi_est.input_range_)
        comp_m = inv_m.compensator(initial_input=float(u[0]))
        step_m = comp_m.step
        lst_m = mpi.evaluate(u[:200_000], mpi.virgin_state(u[0])).tolist()

        def loop_steps_m():
            for v in lst_m:
                step_m(v)

        t_steps_m = best_of(loop_steps_m)
        print(f"[step] Python, bracketing inverse of the modified PI ({mpi.n_channels} channels): {t_steps_m / len(lst_m) * 1e6:.2f} us per call")
        if exe_pi is not None:
            tgt_path = os.path.join(tmp, "y.bin")
            y.astype("<f8").tofile(tgt_path)
            t_cs = run_c(exe_pi, tgt_path, n, "s")
            print(f"[step] generated C, analytic PI inverse: {t_cs / n * 1e9:.0f} ns per call (goal <= 100 ns) -> Python / C = {t_steps / len(lst) / (t_cs / n):.0f}")
            exe_m = build_c(tmp, inv_m, "bench_mpi")
            ym_path = os.path.join(tmp, "ym.bin")
            mpi.evaluate(u, mpi.virgin_state(u[0])).astype("<f8").tofile(ym_path)
            t_cm = run_c(exe_m, ym_path, n, "s")
            print(f"[step] generated C, bracketing inverse of the modified PI: {t_cm / n * 1e9:.0f} ns per call")
        new_families(tmp, u, y, pi, exe_pi is not None)
    return 0


def step_cost(comp, targets):
    step = comp.step
    lst = targets.tolist()

    def loop():
        for v in lst:
            step(v)

    return best_of(loop) / len(lst)


def new_families(tmp, u, y, pi, have_cc, n_fit=100_000):
    """Section 4: the new families against the classical PI on the same record."""
    uf, yf = u[:n_fit], y[:n_fit]
    base = H.PrandtlIshlinskii(n_operators=N_OPS, check="ignore")
    t_base = best_of(lambda: base.fit(uf, yf), repeat=2)
    z = pi.virgin_state(u[0])
    t_fwd_base = best_of(lambda: pi.evaluate(uf, z.copy()))
    comp_base = base.inverse().compensator(initial_input=float(uf[0]))
    targets = base.predict(uf)[:100_000]
    t_step_base = step_cost(comp_base, targets)
    print(f"[families] baseline classical PI ({N_OPS} operators), {n_fit} samples: fit {t_base:.3f} s, "
          f"forward {t_fwd_base / n_fit * 1e9:.0f} ns/sample, Python step {t_step_base * 1e6:.2f} us")
    c_base = None
    if have_cc:
        exe = build_c(tmp, comp_base.inverse, "fam_base")
        p_t = os.path.join(tmp, "fam_targets.bin")
        targets.astype("<f8").tofile(p_t)
        c_base = run_c(exe, p_t, targets.size, "s") / targets.size
    cands = [
        ("generalized PI, symmetric (analytic)", H.GeneralizedPrandtlIshlinskii(n_operators=16, check="ignore")),
        ("generalized PI, asymmetric (bracketing)", H.GeneralizedPrandtlIshlinskii(n_operators=16, asymmetric=True, check="ignore")),
        ("KP Preisach 16x16 (bracketing)", H.KrasnoselskiiPokrovskii(n_levels=16, check="ignore")),
        ("KP Preisach 32x32 (bracketing)", H.KrasnoselskiiPokrovskii(n_levels=32, check="ignore")),
    ]
    for k, (name, est) in enumerate(cands):
        t_fit = best_of(functools.partial(est.fit, uf, yf), repeat=1)
        params = est.parameters_
        t_fwd = best_of(functools.partial(_forward, params, uf))
        comp = est.inverse().compensator(initial_input=float(uf[0]))
        tg = est.predict(uf)[:100_000]
        t_step = step_cost(comp, tg)
        line = (f"[families] {name}, {params.n_channels} channels: fit {t_fit:.3f} s ({t_fit / t_base:.1f}x PI), "
                f"forward {t_fwd / n_fit * 1e9:.0f} ns/sample ({t_fwd / t_fwd_base:.1f}x), "
                f"Python step {t_step * 1e6:.2f} us ({t_step / t_step_base:.1f}x)")
        if have_cc:
            exe = build_c(tmp, comp.inverse, f"fam_{k}")
            p_t = os.path.join(tmp, f"fam_{k}.bin")
            tg.astype("<f8").tofile(p_t)
            c_step = run_c(exe, p_t, tg.size, "s") / tg.size
            line += f", C step {c_step * 1e9:.0f} ns ({c_step / c_base:.1f}x)"
        print(line)


if __name__ == "__main__":
    raise SystemExit(main())
