"""``dhcvt serve-sim``: the simulated rig behind the target protocol (the hardware path without hardware).

Prints ``dhcvt serve-sim: listening on HOST:PORT ...`` (flushed) once it serves, then runs until
Ctrl-C or SIGTERM; ``dhcvt acquire PLAN --backend remote --address HOST:PORT`` talks to it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

COMMAND = ("serve-sim",)
HELP = "serve the simulated rig over the target protocol (UDP) for --backend remote"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", default="as-built", metavar="as-built|as-simulated|FILE.toml",
                        help="rig parameter set (default: as-built)")
    parser.add_argument("--seed", type=int, default=0, help="simulator noise seed (default: 0)")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1)")
    parser.add_argument("--port", type=int, default=0, help="UDP port (default: 0, a free one; printed)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--realtime", dest="realtime", action="store_true", default=True,
                      help="advance on the target's own 1 kHz clock (default)")
    mode.add_argument("--as-fast-as-asked", dest="realtime", action="store_false",
                      help="lock-step: one control period per command (deterministic)")
    parser.add_argument("--watchdog-ms", type=float, default=100.0,
                        help="safe state when commands stop for longer than this, ms (default: 100)")


def run(args: argparse.Namespace) -> int:
    from dhcvt.acquisition.errors import InvalidParameterError
    from dhcvt.acquisition.remote.server import SimTargetServer

    if not 0 <= args.port <= 65535:
        raise InvalidParameterError(f"--port {args.port}: expected 0..65535")
    if not 0.0 < args.watchdog_ms <= 60000.0:
        raise InvalidParameterError(f"--watchdog-ms {args.watchdog_ms}: expected a value in (0, 60000]")
    server = SimTargetServer(rig=args.rig, seed=args.seed, host=args.host, port=args.port,
                             realtime=args.realtime, watchdog_s=args.watchdog_ms / 1000.0)
    mode = "real-time" if args.realtime else "lock-step"
    print(f"dhcvt serve-sim: listening on {server.address_text} ({mode}, rig {args.rig}, seed {args.seed}, "
          f"watchdog {args.watchdog_ms:g} ms)", flush=True)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda signum, frame: server.stop(timeout_s=0.0))
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    stats = server.status()["stats"]
    print(f"dhcvt serve-sim: stopped after {stats['sessions']} session(s), {stats['samples_sent']} samples, "
          f"{stats['watchdog_trips']} watchdog trip(s)", file=sys.stderr)
    return 0
