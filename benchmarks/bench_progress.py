"""Per-period cost of the progress bar in ``run_plan``: tqdm's bar against no bar and the hand-written one.

Run: ``python benchmarks/bench_progress.py [--plan staircase] [--seconds 60] [--repeat 3]
[--baseline REV]``

One process, SimRig (as-built, seed 0), the same plan run over the same run time, interleaved,
best of ``--repeat`` in CPU time (``time.process_time``):

1. ``progress=False`` (the baseline);
2. this tree's bar (tqdm) drawing to a terminal-like stream (``isatty()`` true: redraw at most
   every 0.1 s) and to a plain stream (a line every 5 s);
3. the hand-written bar of ``--baseline`` (``acquisition/progress.py`` read with ``git show``),
   put in place of this tree's in the run loop, on the same two streams.

Prints the CPU time per control period and its difference to the run without a bar.
"""

from __future__ import annotations

import argparse
import io
import shutil
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import dhcvt.acquisition.run_loop as run_loop
from dhcvt.acquisition.backends import make_rig
from dhcvt.acquisition.plans import make_plan

REPO = Path(__file__).resolve().parents[1]
#: The last revision with the hand-written bar.
BASELINE_REV_DEFAULT = "549d2a9"


class TerminalLike(io.StringIO):
    def isatty(self) -> bool:
        return True


def load_old_bar(rev: str) -> type:
    source = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:acquisition/progress.py"], check=True,
                            capture_output=True, text=True).stdout
    module = types.ModuleType("_baseline_progress")
    sys.modules[module.__name__] = module
    exec(compile(source, f"{rev}:acquisition/progress.py", "exec"), module.__dict__)
    return module.ProgressBar


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plan", default="staircase")
    ap.add_argument("--seconds", type=float, default=60.0, help="run time per run, s")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", default=BASELINE_REV_DEFAULT)
    args = ap.parse_args()
    tqdm_bar, old_bar = run_loop.ProgressBar, load_old_bar(args.baseline)
    tmp = Path(tempfile.mkdtemp(prefix="bench-progress-"))
    counter = iter(range(10**6))
    cases = {
        "no bar": (None, None),
        "tqdm, terminal": (tqdm_bar, TerminalLike),
        "tqdm, log stream": (tqdm_bar, io.StringIO),
        "hand-written, terminal": (old_bar, TerminalLike),
        "hand-written, log stream": (old_bar, io.StringIO),
    }
    best = {name: float("inf") for name in cases}
    periods = {}
    for _ in range(args.repeat):
        for name, (bar_class, stream_class) in cases.items():
            run_loop.ProgressBar = bar_class or tqdm_bar
            rig = make_rig("sim", rig="as-built", seed=0)
            out = tmp / f"r{next(counter)}"
            t0 = time.process_time()
            result = run_loop.run_plan(rig, make_plan(args.plan), out, progress=bar_class is not None,
                                       progress_stream=stream_class() if stream_class else None,
                                       max_duration_s=args.seconds, truth_channels=())
            best[name] = min(best[name], time.process_time() - t0)
            rig.close()
            periods[name] = result.n_rows
            shutil.rmtree(out)
    run_loop.ProgressBar = tqdm_bar
    base = best["no bar"] / periods["no bar"]
    print(f"{args.plan}, {args.seconds:g} s of run time ({periods['no bar']} periods), best of {args.repeat}")
    print(f"{'bar':<28}{'µs/period':>12}{'vs no bar, µs':>16}{'ratio':>8}")
    for name in cases:
        per = best[name] / periods[name]
        print(f"{name:<28}{1e6 * per:>12.2f}{1e6 * (per - base):>+16.2f}{per / base:>8.3f}")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
