"""Per-control-period cost of ``run_plan`` on SimRig: this tree against a baseline revision.

Run: ``python benchmarks/bench_run_loop.py [--plans cpa staircase] [--seconds S] [--repeat 1]
[--baseline REV]``

Everything is measured in the same process as CPU time (``time.process_time``: on a shared
machine wall time also counts waiting for a core), interleaved, best of ``--repeat``, on SimRig
(as-built, seed 0):

1. bare loop: ``read → plan.step → write → advance`` with nothing else (this tree's SimRig);
2. ``run_plan`` of the *baseline*: ``acquisition/{run_loop,interlocks,dataset_writer,progress}.py``
   and ``acquisition/sim/simrig.py`` as they were at ``--baseline`` (read with ``git show``,
   loaded as private modules; plans, controllers and physics are this tree's, so only the
   run-loop side differs);
3. ``run_plan`` of this tree;

each with every truth channel logged (the CLI default) and with ``truth_channels=()``. Each
is timed over S s of run time (default: the plan's whole run) and over one period; the
per-period cost is the difference over the periods run, so the fixed set-up (plan start, git
provenance, metadata writes) cancels. The ratio ``baseline / this tree`` is the speed-up.
The ``data.csv`` of the two full runs are compared byte for byte (``identical``), else the
largest difference in units of the last written digit is printed.
"""

from __future__ import annotations

import argparse
import functools
import math
import re
import shutil
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

from dhcvt.acquisition.backends import make_rig
from dhcvt.acquisition.plan import RigInfo
from dhcvt.acquisition.plans import make_plan
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.run_loop import run_plan

REPO = Path(__file__).resolve().parents[1]
#: Revision whose run-loop side is the baseline (the last one before the overhead work).
BASELINE_REV_DEFAULT = "1a96678b028405bf649964d10660bba983634ed7"
# module name -> path; loaded in this order, each importing the earlier ones
BASELINE_MODULES = (
    ("dhcvt.acquisition.progress", "acquisition/progress.py"),
    ("dhcvt.datasets.writer", "acquisition/dataset_writer.py"),
    ("dhcvt.acquisition.interlocks", "acquisition/interlocks.py"),
    ("dhcvt.acquisition.sim.simrig", "acquisition/sim/simrig.py"),
    ("dhcvt.acquisition.run_loop", "acquisition/run_loop.py"),
)


#: Modules renamed when the libraries moved under the ``dhcvt`` namespace (old name -> new name);
#: every other ``acquisition.X`` / ``ident.X`` / ``hysteresis.X`` became ``dhcvt.<the same>``.
_RENAMED = {
    "ident.dataset": "dhcvt.datasets.dataset",
    "ident.dataset_import": "dhcvt.datasets.log_import",
    "acquisition.dataset_writer": "dhcvt.datasets.writer",
    "acquisition._csv_kernel": "dhcvt.datasets._csv_kernel",
}
_OLD_IMPORT = re.compile(r"^(\s*from\s+)((?:acquisition|ident|hysteresis)(?:\.\w+)*)(\s+import\b)", re.M)


def _namespaced_imports(source: str) -> str:
    """A baseline from before the ``dhcvt`` namespace, with its imports under their new names."""
    def new_name(m: re.Match[str]) -> str:
        old = m.group(2)
        return m.group(1) + _RENAMED.get(old, "dhcvt." + old) + m.group(3)
    return _OLD_IMPORT.sub(new_name, source)


def load_baseline(rev: str) -> dict[str, types.ModuleType]:
    """The baseline's run-loop modules as private modules ``_baseline_<name>``."""
    loaded: dict[str, types.ModuleType] = {}
    for name, path in BASELINE_MODULES:
        source = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:{path}"], check=True,
                                capture_output=True, text=True).stdout
        source = _namespaced_imports(source)
        for earlier in loaded:
            source = source.replace(f"from {earlier} import", f"from _baseline_{earlier.rsplit('.', 1)[1]} import")
        private = f"_baseline_{name.rsplit('.', 1)[1]}"
        module = types.ModuleType(private)
        module.__file__ = f"{rev[:7]}:{path}"
        sys.modules[private] = module  # dataclasses look their module up while the class is built
        exec(compile(source, module.__file__, "exec"), module.__dict__)
        loaded[name] = module
    return loaded


def cpu_time(fn) -> float:
    """CPU time of ``fn()`` in s (user + system of this process: robust on a shared machine,
    where wall time also counts the time the process waits for a core)."""
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def csv_difference(a: Path, b: Path) -> str:
    """``identical``, or the largest difference in units of the 12th significant digit."""
    if a.read_bytes() == b.read_bytes():
        return "identical"
    x = np.genfromtxt(a, delimiter=",", skip_header=1)
    y = np.genfromtxt(b, delimiter=",", skip_header=1)
    if x.shape != y.shape:
        return f"DIFFERENT shapes {x.shape} vs {y.shape}"
    scale = np.maximum(np.abs(x), np.abs(y))
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(scale > 0, np.abs(x - y) / scale, 0.0)
    return f"text differs; largest difference {np.nanmax(rel) / 1e-12:.2f} units of the 12th digit"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", nargs="+", default=["cpa", "staircase"])
    ap.add_argument("--seconds", type=float, default=None,
                    help="run time of the long measurement, s (default: the plan's whole run)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--baseline", default=BASELINE_REV_DEFAULT, help="git revision of the baseline run loop")
    args = ap.parse_args()
    base = load_baseline(args.baseline)
    base_run_plan = base["dhcvt.acquisition.run_loop"].run_plan
    base_simrig = base["dhcvt.acquisition.sim.simrig"].SimRig
    tmp = Path(tempfile.mkdtemp(prefix="bench-run-loop-"))
    counter = iter(range(10**6))
    params = load_rig_params("as-built")

    def bare(plan_name: str, s: float) -> None:
        rig, plan = make_rig("sim"), make_plan(plan_name)
        plan.start(RigInfo(rig.control_period_s, rig.encoders, rig.parameters))
        for _ in range(int(round(s / 0.001))):
            step = plan.step(rig.read())
            if step.done:
                break
            rig.write(step.command)
            rig.advance()
        rig.close()

    def looped(plan_name: str, last_out: dict[str, Path], n_rows: dict[str, int],
               s: float, truth, which: str) -> None:
        rig = base_simrig(params, seed=0) if which == "baseline" else make_rig("sim")
        runner = base_run_plan if which == "baseline" else run_plan
        out = tmp / f"r{next(counter)}"
        result = runner(rig, make_plan(plan_name), out, progress=False, max_duration_s=s, truth_channels=truth)
        rig.close()
        key = f"{which} {truth is None}"
        if s > 0.01:  # the long run: keep for the comparison
            last_out[key] = out
            n_rows[plan_name] = result.n_rows

    # Each variant binds its plan and result dicts now (functools.partial), not by closure: a
    # closure would see whatever the loop variables hold when it is called.
    for plan_name in args.plans:
        seconds = args.seconds if args.seconds is not None else float(make_plan(plan_name).duration_s())
        last_out: dict[str, Path] = {}
        n_rows: dict[str, int] = {}
        variants = [("bare loop", functools.partial(bare, plan_name))]
        for truth, label in ((None, "all truth"), ((), "no truth")):
            for which in ("baseline", "this tree"):
                variants.append((f"run_plan {which}, {label}",
                                 functools.partial(looped, plan_name, last_out, n_rows,
                                                   truth=truth, which=which)))
        for _, fn in variants:  # warm-up: imports, compiled kernels, file-system caches
            fn(0.05)
        # interleaved repeats, best of each: a burst of load elsewhere hits all variants alike
        fixed = {label: math.inf for label, _ in variants}
        long = dict(fixed)
        for _ in range(args.repeat):
            for label, fn in variants:
                fixed[label] = min(fixed[label],
                                   min(cpu_time(functools.partial(fn, 0.001)) for _ in range(3)))
                long[label] = min(long[label], cpu_time(functools.partial(fn, seconds)))
        results = {label: (fixed[label], long[label]) for label, _ in variants}
        n = n_rows[plan_name]  # periods actually run (the plan may finish early)
        per = {label: (t_long - t_fixed) / n for label, (t_fixed, t_long) in results.items()}
        print(f"plan {plan_name!r}: {n} periods ({seconds} s planned), best of {args.repeat}, baseline {args.baseline[:7]}")
        bare_us = per["bare loop"]
        for label, cost in per.items():
            print(f"  {label:<34} {cost * 1e6:7.1f} us/period  real-time x{0.001 / cost:6.1f}  "
                  f"x{cost / bare_us:.2f} of bare  (whole run {results[label][1]:.2f} s CPU)")
        for truth, label in ((True, "all truth"), (False, "no truth")):
            b, t = per[f"run_plan baseline, {label}"], per[f"run_plan this tree, {label}"]
            same = csv_difference(last_out[f"baseline {truth}"] / "data.csv", last_out[f"this tree {truth}"] / "data.csv")
            print(f"  {label}: baseline/this tree = {b / t:.2f}x per period; "
                  f"overhead over bare {(b - bare_us) * 1e6:.1f} -> {(t - bare_us) * 1e6:.1f} us; data.csv {same}")
        for out in last_out.values():
            shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
