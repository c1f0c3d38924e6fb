"""``dhcvt serve-sim``: the simulator as a real-time target (protocol version 2, the hardware path without hardware).

The simulator's target-side control (the same compiled code as ``--backend sim``) runs on the
target's own clock; the host streams set-point blocks ahead and collects every sample. Prints
``dhcvt serve-sim: listening on HOST:PORT ...`` (flushed) once it serves, then runs until Ctrl-C or
SIGTERM; ``dhcvt acquire PLAN --backend remote --address HOST:PORT`` talks to it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

COMMAND = ("serve-sim",)
HELP = "serve the simulated rig as a real-time target over UDP (protocol v2) for --backend remote"


def register(parser: argparse.ArgumentParser) -> None:
    from dhcvt.acquisition.remote.server import LOOKAHEAD_DEFAULT_S, WATCHDOG_DEFAULT_S

    parser.add_argument("--rig", default="as-built", metavar="as-built|as-simulated|FILE.toml",
                        help="rig parameter set (default: as-built)")
    parser.add_argument("--seed", type=int, default=0, help="simulator noise seed (default: 0)")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1)")
    parser.add_argument("--port", type=int, default=0, help="UDP port (default: 0, a free one; printed)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--realtime", dest="realtime", action="store_true", default=True,
                      help="run on the target's own 1 kHz clock (default)")
    mode.add_argument("--as-fast-as-asked", dest="realtime", action="store_false",
                      help="execute every buffered set-point at once (deterministic tests)")
    parser.add_argument("--lookahead-ms", type=float, default=1000.0 * LOOKAHEAD_DEFAULT_S,
                        help="set-point look-ahead the host keeps queued, ms (default: %(default)g; the "
                             "telemetry buffer holds twice as much)")
    parser.add_argument("--watchdog-ms", type=float, default=1000.0 * WATCHDOG_DEFAULT_S,
                        help="host-gone watchdog after the set-point buffer runs dry, ms (default: %(default)g)")
    parser.add_argument("--key-file", default=None, metavar="FILE",
                        help="pre-shared key: every datagram carries an HMAC-SHA256 tag and a counter; others are "
                             "dropped (the host gives the same --key-file)")
    parser.add_argument("--allow-takeover", action="store_true",
                        help="let a HELLO from another host address or port replace a live session (default: "
                             "refused as busy until the session ends by BYE or the host-gone watchdog)")


def run(args: argparse.Namespace) -> int:
    from dhcvt.acquisition.errors import InvalidParameterError
    from dhcvt.acquisition.remote.sim_serve import sim_target_server

    if not 0 <= args.port <= 65535:
        raise InvalidParameterError(f"--port {args.port}: expected 0..65535")
    if not 0.0 < args.watchdog_ms <= 60000.0:
        raise InvalidParameterError(f"--watchdog-ms {args.watchdog_ms}: expected a value in (0, 60000]")
    if not 1.0 <= args.lookahead_ms <= 60000.0:
        raise InvalidParameterError(f"--lookahead-ms {args.lookahead_ms}: expected a value in [1, 60000]")
    from dhcvt.acquisition.remote.auth import load_key, warn_if_exposed

    key = None if args.key_file is None else load_key(args.key_file)
    warning = warn_if_exposed(args.host, key)
    if warning:
        print(f"dhcvt serve-sim: {warning}", file=sys.stderr, flush=True)
    server = sim_target_server(rig=args.rig, seed=args.seed, host=args.host, port=args.port, realtime=args.realtime,
                               watchdog_s=args.watchdog_ms / 1000.0, lookahead_s=args.lookahead_ms / 1000.0,
                               allow_takeover=args.allow_takeover, key=key)
    mode = "real-time" if args.realtime else "as fast as asked"
    print(f"dhcvt serve-sim: listening on {server.address_text} (protocol v2, {mode}, rig {args.rig}, seed "
          f"{args.seed}, look-ahead {args.lookahead_ms:g} ms, watchdog {args.watchdog_ms:g} ms)", flush=True)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda signum, frame: server.stop(timeout_s=0.0))
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    st = server.status()
    stats = st["stats"]
    print(f"dhcvt serve-sim: stopped after {stats['sessions']} session(s), {stats['periods_executed']} periods, "
          f"{stats['faults']} fault(s), {stats['late_blocks']} late block(s), {stats['overruns']} overrun(s)",
          file=sys.stderr)
    for line in st["fault_log"]:
        print(f"dhcvt serve-sim: fault: {line}", file=sys.stderr)
    return 0
