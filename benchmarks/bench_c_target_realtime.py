"""The C reference target's real-time loop under load: period timing of full CPA plans.

Builds the C target with the exported control of the CPA plan (the given compensator and friction
feed-forward, e.g. those ``dhcvt demo`` fits), starts two CPU-bound processes that keep both
cores busy, and runs ``--runs`` CPA plans against the target with its period thread at
SCHED_FIFO (``--rt-priority 80``) and again with normal scheduling (``--rt-priority 0``). During
the first run a second client on loopback sends HELLO, SETPOINTS with the live session id and BYE
from another port. Then a keyed target: a wrong key and no key cannot start a session; during a
run a forged datagram (wrong tag) and a replayed one are sent. Prints one JSON line per run (status,
the target's timing: wake-up latency and execution time p50/p99/max in µs, overruns; its counters
of refused datagrams) and writes them all to ``OUT/results.json``.

The host runs in this process: give it priority over the load (``nice -n -10``), as a rig's host
would have; the load and the target are started at normal priority.

Usage: ``nice -n -10 .venv/bin/python benchmarks/bench_c_target_realtime.py --compensator C.json
--friction F.json --out DIR [--runs 3]``
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from c_reference_target import build_target

from dhcvt.acquisition.backends import make_rig
from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.interlocks import InterlockLimits
from dhcvt.acquisition.plan import RigInfo
from dhcvt.acquisition.plans import make_plan
from dhcvt.acquisition.remote import auth
from dhcvt.acquisition.remote import protocol as P
from dhcvt.acquisition.remote.client import RemoteTarget
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.run_loop import run_plan
from dhcvt.acquisition.target.blocks import setpoint_block


def start_target(binary: Path, *args: str) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(["nice", "-n", str(-os.nice(0)), str(binary), "--port", "0", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    return proc, line.split("listening on ")[1].split()[0]


def intruder(address: str, rig: Any, log: list[str]) -> None:
    """HELLO, SETPOINTS with the live session id, BYE: from another port, 12 s into the run."""
    time.sleep(12.0)
    host, port = address.split(":")
    live = rig._session
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        s.settimeout(1.0)
        for data in (P.encode_hello(live ^ 0x5A5A5A5A, {"client": "intruder"}),
                     P.encode_setpoints(live, 1, first_period=20000, telemetry_ack=0, rows=setpoint_block(20000, 10)),
                     P.encode_request(P.MSG_BYE, live, 99999)):
            s.sendto(data, (host, int(port)))
            try:
                log.append(P.decode(s.recvfrom(65535)[0])[1].text)
            except OSError as exc:
                log.append(f"no answer: {exc}")


def forger(address: str, rig: Any, log: list[str]) -> None:
    """A forged datagram (the live session from the host's port, wrong key) and a replayed one."""
    time.sleep(12.0)
    import numpy as np

    beat = P.encode_setpoints(rig._session, 1, first_period=0, telemetry_ack=0, rows=np.zeros(0, rig.setpoint_dtype))
    rig._sock.send(auth.Sealer(bytes(32), auth.HOST_TO_TARGET).seal(beat))
    genuine = rig._sealer.seal(beat)
    rig._sock.send(genuine)
    rig._sock.send(genuine)
    log.append("sent 1 forged, 1 genuine and its replay")


def run(address: str, out: Path, options: dict[str, str], key_file: str | None = None, side: Any = None
        ) -> dict[str, Any]:
    rig = make_rig("remote", address=address, key_file=key_file)
    log: list[str] = []
    thread = threading.Thread(target=side, args=(address, rig, log)) if side else None
    if thread:
        thread.start()
    try:
        result = run_plan(rig, make_plan("cpa", **options), out, progress=False)
    finally:
        rig.close()
        if thread:
            thread.join()
    target_run = json.loads((out / "meta.json").read_text()).get("target_run", {})
    return {"status": result.status, "reason": result.reason, "rows": result.n_rows,
            "timing": target_run.get("timing"), "stats": target_run.get("stats"), "side": log}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--compensator", required=True)
    parser.add_argument("--friction", required=True)
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=False)
    options = {"compensator": args.compensator, "input_friction": args.friction}
    params = load_rig_params("as-built")
    documents = make_plan("cpa", **options).begin(RigInfo(params.control_period_s, params.encoders, params),
                                                  InterlockLimits.from_rig_params(params))
    binary = build_target(out / "build", documents)
    key_file = out / "rig.key"
    key_file.write_text(os.urandom(32).hex() + "\n")
    results: dict[str, Any] = {}
    load = [subprocess.Popen(["nice", "-n", str(-os.nice(0)), sys.executable, "-c", "while True: pass"])
            for _ in range(2)]  # nice execs python: kill() below ends the load itself
    try:
        for mode, priority in (("fifo", "80"), ("normal", "0")):
            proc, address = start_target(binary, "--rt-priority", priority)
            for i in range(args.runs):
                label = f"{mode}-{i + 1}"
                results[label] = run(address, out / label, options,
                                     side=intruder if (mode == "fifo" and i == 0) else None)
                print(label, json.dumps(results[label]), flush=True)
            proc.terminate()
            proc.wait(5)
        proc, address = start_target(binary, "--rt-priority", "80", "--key-file", str(key_file))
        for what, key in (("wrong key", os.urandom(32)), ("no key", None)):
            try:
                RemoteTarget(address, key=key, connect_timeout_s=0.5).close()
                results[what] = "connected (unexpected)"
            except RigError as exc:
                results[what] = str(exc)
            print(what, results[what], flush=True)
        results["keyed"] = run(address, out / "keyed", options, key_file=str(key_file), side=forger)
        print("keyed", json.dumps(results["keyed"]), flush=True)
        proc.terminate()
        proc.wait(5)
    finally:
        for p in load:
            p.kill()
            p.wait()
    (out / "results.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
