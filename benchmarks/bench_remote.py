"""Protocol-v2 link throughput: a CPA plan over loopback against serve-sim's target, as fast as asked.

Prints the real-time factor of the CPA plan (control on the target) run through the transport
(set-point blocks out, telemetry blocks in, acknowledgements, on 127.0.0.1) against the same plan
in process in the same run, and the link's share of the time. In real time the link needs a
real-time factor of 1; what it has beyond that is the margin a busy host or target has.

Usage: ``.venv/bin/python benchmarks/bench_remote.py [--seconds S]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from dhcvt.acquisition.backends import make_rig
from dhcvt.acquisition.plans import make_plan
from dhcvt.acquisition.remote.sim_serve import sim_target_server
from dhcvt.acquisition.run_loop import run_plan


def cpa_options(seconds: float) -> dict[str, str]:
    motion = max(1.0, seconds - 1.4)
    return {"init_time_s": "0.4", "spin_up_start_s": "0.6", "motion_start_s": "1.4", "motion_time_s": str(motion)}


def timed(rig, options: dict[str, str], out: Path) -> tuple[float, float]:
    t0 = time.perf_counter()
    result = run_plan(rig, make_plan("cpa", **options), out, progress=False)
    wall = time.perf_counter() - t0
    assert result.complete, result.reason
    return result.run_time_s, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="CPA run time, s (default 20)")
    args = parser.parse_args()
    options = cpa_options(args.seconds)
    with tempfile.TemporaryDirectory() as tmp:
        rig = make_rig("sim", seed=1)
        timed(rig, cpa_options(2.0), Path(tmp) / "warm")  # compile once
        run_s, wall_in = timed(make_rig("sim", seed=1), options, Path(tmp) / "inproc")
        server = sim_target_server(seed=1, realtime=False).start()
        try:
            remote = make_rig("remote", address=server.address_text)
            try:
                _, wall_link = timed(remote, options, Path(tmp) / "remote")
                summary = remote.link_summary()
            finally:
                remote.close()
        finally:
            server.stop()
    print(f"CPA, {run_s:.1f} s of run time")
    print(f"  in process (baseline)      {run_s / wall_in:8.1f}x real time")
    print(f"  over the link, loopback    {run_s / wall_link:8.1f}x real time   ({wall_link / wall_in:.2f}x the baseline's "
          "wall time)")
    print(f"  {summary}")


if __name__ == "__main__":
    main()
