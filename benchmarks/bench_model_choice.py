"""Cost of the hysteresis model choice; one command: ``python benchmarks/bench_model_choice.py``.

Times :func:`dhcvt.hysteresis.select_model` (cross-validation of every candidate, then the
refit of the chosen one) with the default candidates, against the same candidates without
those with thresholds at the reversal quantiles (``thresholds='reversals'``), in the same run,
on two records of a Masing law (a classical PI with exponentially falling weights plus an
exponential static part; Iwan 1966): two experiments at two amplitudes (blocks of every
experiment decide) and one major loop with reversals inside it (each branch between
reversals held out, the minor loops' branches deciding).
Prints CPU time (``time.process_time``, this process) and wall time, best of ``--repeat``,
and their ratios to the baseline.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from dhcvt import hysteresis as H

LAW = H.PIParameters(tuple(np.linspace(0.0, 1.2, 24)), tuple(0.25 * np.exp(-np.linspace(0.0, 1.2, 24) / 0.35) / 24 * 8))


def _law(u: np.ndarray) -> np.ndarray:
    return LAW.evaluate(u, LAW.virgin_state(float(u[0]))) + 0.3 * np.expm1(u)


def _cycles(amplitude: float, n: int = 200) -> np.ndarray:
    return amplitude * np.sin(2.0 * np.pi * np.linspace(0.0, 2.0, n + 1))


def _through(points, n_per_unit: int = 60) -> np.ndarray:
    out = [np.array([float(points[0])])]
    for a, b in zip(points[:-1], points[1:], strict=True):
        t = np.linspace(0.0, 1.0, max(2, int(abs(b - a) * n_per_unit)) + 1)[1:]
        out.append(a + (b - a) * (1.0 - np.cos(np.pi * t)) / 2.0)
    return np.concatenate(out)


def _records(rng: np.random.Generator) -> dict[str, tuple[np.ndarray, np.ndarray, list[int]]]:
    small, large = _cycles(0.3), _cycles(1.3)
    u2 = np.concatenate([small, large])
    y2 = np.concatenate([_law(small), _law(large)])
    u1 = _through([0.0, 1.2, -1.2, 1.2, 0.4, 0.9, -1.2, -0.3, -0.8, 1.2, -1.2])
    y1 = _law(u1)
    noise = lambda y: y + rng.normal(0.0, 1e-3 * float(np.ptp(y)), y.size)  # noqa: E731
    return {"two amplitudes": (u2, noise(y2), [small.size]), "major loop with reversals": (u1, noise(y1), [])}


def _time(fn, repeat: int) -> tuple[float, float, object]:
    best_cpu, best_wall, out = float("inf"), float("inf"), None
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        best_cpu = min(best_cpu, time.process_time() - c0)
        best_wall = min(best_wall, time.perf_counter() - w0)
    return best_cpu, best_wall, out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=2, help="best of this many runs (default 2)")
    ap.add_argument("--n-operators", type=int, nargs="+", default=[8, 16], help="candidate sizes (default 8 16)")
    args = ap.parse_args(argv)
    every = H.default_candidates(tuple(args.n_operators))
    base = tuple(c for c in every if dict(c.options).get("thresholds") != "reversals")
    print(f"candidates: {len(every)} (default), {len(base)} without reversal thresholds (baseline)")
    for name, (u, y, starts) in _records(np.random.default_rng(0)).items():
        H.select_model(u, y, record_starts=starts, check="ignore", candidates=base[:1])  # compile the kernels
        rows = {}
        for label, cands in (("baseline", base), ("default", every)):
            def choose(c=cands, u=u, y=y, starts=starts):
                return H.select_model(u, y, record_starts=starts, check="ignore", candidates=c)

            rows[label] = _time(choose, args.repeat)
        (cb, wb, sb), (cd, wd, sd) = rows["baseline"], rows["default"]
        print(f"{name} ({u.size} samples): baseline CPU {cb:.2f} s wall {wb:.2f} s; default CPU {cd:.2f} s "
              f"wall {wd:.2f} s; ratio CPU {cd / cb:.2f} wall {wd / wb:.2f}")
        for label, sel in (("baseline", sb), ("default", sd)):
            r = sel.results[sel.chosen]  # type: ignore[attr-defined]
            print(f"  {label} choice: {r.candidate.label}, held-out RMS {r.holdout_rmse_percent_of_span:.3g} % / "
                  f"max {r.holdout_max_abs_error_percent_of_span:.3g} % of span")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
