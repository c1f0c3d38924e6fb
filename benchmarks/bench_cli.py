"""Start-up of the ``dhcvt`` command line: ``dhcvt --help`` and ``dhcvt demo --help``.

Run: ``python benchmarks/bench_cli.py [--repeat N]``

Each command runs ``N`` times in a fresh interpreter (this one, ``sys.executable``); for each it
prints the best and the median of the CPU time (user + system of the child, from
``os.wait4``: on a shared machine wall time also counts waiting for a core) and of the wall
time. Baselines measured in the same run: ``python -c pass`` (the interpreter alone) and
``python -c "import numpy"``; and, for what a command's arguments cost, the whole parser with
every command's arguments registered (``build_parser()``: what the CLI built at every start
before it registered only the command given). It also lists the heavy libraries that each
command imported (pandas, scipy, numba, matplotlib: none is needed to print a help).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

HEAVY = ("pandas", "scipy", "numba", "matplotlib")

_SHOW_HEAVY = (
    "import sys, runpy; sys.argv = ['dhcvt', *{args!r}]\n"
    "try:\n    runpy.run_module('dhcvt', run_name='__main__')\n"
    "except SystemExit:\n    pass\n"
    "print(' '.join(m for m in {heavy!r} if m in sys.modules), file=sys.stderr)\n"
)


def _time_once(cmd: list[str]) -> tuple[float, float]:
    """(CPU s, wall s) of one run of ``cmd``, its output discarded."""
    w0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - w0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit code {proc.returncode}")
    return usage.ru_utime + usage.ru_stime, wall


def _heavy_imported(args: list[str]) -> str:
    done = subprocess.run([sys.executable, "-c", _SHOW_HEAVY.format(args=args, heavy=HEAVY)],
                          capture_output=True, text=True, check=True)
    return done.stderr.strip().splitlines()[-1] if done.stderr.strip() else ""


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="runs of each command (default: 7)")
    args = ap.parse_args(argv)
    py = sys.executable
    cases: list[tuple[str, list[str], list[str] | None]] = [
        ("python -c pass", [py, "-c", "pass"], None),
        ("python -c 'import numpy'", [py, "-c", "import numpy"], None),
        ("dhcvt --help", [py, "-m", "dhcvt", "--help"], ["--help"]),
        ("dhcvt demo --help", [py, "-m", "dhcvt", "demo", "--help"], ["demo", "--help"]),
        ("every command's arguments (build_parser())",
         [py, "-c", "from dhcvt.cli import build_parser; build_parser().format_help()"], None),
    ]
    print(f"{args.repeat} runs each; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{'command':<44} {'cpu best':>9} {'median':>7} {'wall best':>10} {'median':>7}  "
          f"{'x pass':>7}  heavy imports")
    results: dict[str, tuple[float, float]] = {}
    for label, cmd, cli_args in cases:
        runs = [_time_once(cmd) for _ in range(args.repeat)]
        cpu = [c for c, _ in runs]
        wall = [w for _, w in runs]
        results[label] = (min(cpu), min(wall))
        base = results["python -c pass"][0]
        heavy = _heavy_imported(cli_args) if cli_args is not None else ""
        print(f"{label:<44} {min(cpu):8.3f}s {statistics.median(cpu):6.3f}s {min(wall):9.3f}s "
              f"{statistics.median(wall):6.3f}s  {min(cpu) / base:6.1f}x  {heavy or '-'}")
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
