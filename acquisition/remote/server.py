"""A rig served over the target protocol: what ``dhcvt serve-sim`` runs (simulator behind UDP).

:class:`SimTargetServer` plays the real-time target of ``acquisition/remote/PROTOCOL.md`` for
any :class:`acquisition.rig.Rig` (by default a fresh ``SimRig`` per session, the same as
``make_rig('sim', rig=..., seed=...)`` in process):

* **lock-step** (``realtime=False``, "as fast as asked"): one COMMAND for period *k* applies
  the command, advances the rig one control period and answers with the SAMPLE of *k + 1*.
  Deterministic: a plan over the protocol gives the dataset it gives in process.
* **real-time** (``realtime=True``): the target's own clock ticks every control period
  (1 kHz); at each tick the newest command received is applied, the rig advances and the
  SAMPLE is sent, whether or not the client kept up.

Watchdog: while RUNNING, once the first COMMAND after START has arrived, a silence of more
than ``watchdog_s`` (default 0.1 s) puts the rig in its safe state (``enter_safe_state``, safe
command held), latches state FAULT and sends a FAULT report; COMMANDs are then answered with
FAULT until the client ARMs again.

Examples
--------
>>> server = SimTargetServer(rig="as-built", seed=0).start()   # doctest: +SKIP
>>> server.address                                              # doctest: +SKIP
('127.0.0.1', 40123)
>>> server.stop()                                               # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import math
import select
import socket
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.rig import SAFE_COMMAND, Rig, RigCommand
from dhcvt.acquisition.remote import protocol as P

WATCHDOG_DEFAULT_S = 0.1
#: Real time: ticks run back to back to catch up at most this many periods, then the clock resyncs.
MAX_CATCH_UP_PERIODS = 20
_IDLE_POLL_S = 0.02
_ACK_CACHE = 32


class SimTargetServer:
    """Serve a rig over the target protocol on UDP (one client session at a time).

    Parameters
    ----------
    rig_factory : callable, optional
        Builds a fresh rig for every session (HELLO). Default: ``SimRig(load_rig_params(rig),
        seed=seed)``.
    rig : str
        Rig parameter set for the default factory (``'as-built'``, ``'as-simulated'``, a TOML path).
    seed : int
        Simulator seed for the default factory.
    host : str
        Address to bind (default loopback).
    port : int
        UDP port; 0 picks a free one (see :attr:`address`).
    realtime : bool
        Real-time mode on the target's own clock instead of lock-step.
    watchdog_s : float
        Command watchdog, s (default 0.1).
    identity : str, optional
        Target identity reported in the handshake.
    warm_up : bool
        Build one rig and advance it once before serving (compiles the simulator kernel so that
        the first COMMAND is not answered late).
    """

    def __init__(
        self,
        rig_factory: Callable[[], Rig] | None = None,
        *,
        rig: str = "as-built",
        seed: int = 0,
        host: str = "127.0.0.1",
        port: int = 0,
        realtime: bool = False,
        watchdog_s: float = WATCHDOG_DEFAULT_S,
        identity: str | None = None,
        warm_up: bool = True,
    ) -> None:
        if not (isinstance(watchdog_s, (int, float)) and math.isfinite(watchdog_s) and 0.0 < watchdog_s <= 60.0):
            raise ValueError(f"SimTargetServer: watchdog_s must be in (0, 60] s, got {watchdog_s!r}")
        if rig_factory is None:
            from dhcvt.acquisition.rig_params import load_rig_params
            from dhcvt.acquisition.sim import SimRig

            params = load_rig_params(rig)

            def rig_factory() -> Rig:
                return SimRig(params, seed=seed)

        self._factory = rig_factory
        self._seed = int(seed)
        self._rig_name = str(rig)
        self.realtime = bool(realtime)
        self.watchdog_s = float(watchdog_s)
        self._identity = identity
        if warm_up:
            r = self._factory()
            try:
                r.read()
                r.write(SAFE_COMMAND)
                r.advance()
            finally:
                r.close()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, int(port)))
        self._sock.setblocking(False)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._rig: Rig | None = None
        self._peer: tuple[str, int] | None = None
        self._session = 0
        self._hello_ack = b""
        self._state = P.STATE_IDLE
        self._fault = P.FAULT_NONE
        self._fault_text = ""
        self.fault_log: list[str] = []
        self.documents: dict[str, tuple[bytes, str]] = {}
        self._uploads: dict[int, bytearray] = {}
        self._acks: OrderedDict[int, bytes] = OrderedDict()
        self._k = 0
        self._held = SAFE_COMMAND
        self._last_cmd_seq = -1
        self._last_cmd_time = 0.0
        self._wd_armed = False
        self._next_tick = 0.0
        self._last_sample = b""
        self._truth_keys: tuple[str, ...] = ()
        self._stats = dict.fromkeys(
            ("datagrams", "malformed", "foreign", "refused", "sessions", "commands", "duplicate_commands",
             "stale_commands", "missed_commands", "samples_sent", "overruns", "watchdog_trips"), 0)

    # --- lifecycle ----------------------------------------------------------------------------
    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port)."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    @property
    def address_text(self) -> str:
        """``'HOST:PORT'`` as ``RemoteRig`` and ``--address`` take it."""
        host, port = self.address
        return f"{host}:{port}"

    def start(self) -> "SimTargetServer":
        """Serve in a daemon thread; returns ``self``."""
        if self._thread is not None:
            raise RuntimeError("SimTargetServer.start: already started")
        self._thread = threading.Thread(target=self.serve_forever, name="dhcvt-serve-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop serving (safe state first), join the thread, close the socket. Idempotent."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self._end_session()
        try:
            self._sock.close()
        except OSError:
            pass

    def __enter__(self) -> "SimTargetServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def status(self) -> dict[str, Any]:
        """State, fault, period, held command, documents' sha256 and link counters (a copy)."""
        with self._lock:
            return {
                "state": P.STATE_NAMES[self._state],
                "mode": "real-time" if self.realtime else "lock-step",
                "fault": P.FAULT_NAMES[self._fault],
                "fault_text": self._fault_text,
                "fault_log": list(self.fault_log),
                "period": self._k,
                "held_command": {"motor_torque_Nm": self._held.motor_torque_Nm,
                                 "drive_torque_Nm": self._held.drive_torque_Nm},
                "documents": {kind: digest for kind, (_, digest) in self.documents.items()},
                "stats": dict(self._stats),
                "watchdog_ms": round(self.watchdog_s * 1000.0),
            }

    @property
    def rig(self) -> Rig | None:
        """The current session's rig (tests inspect it after the server stopped)."""
        return self._rig

    # --- main loop ----------------------------------------------------------------------------
    def serve_forever(self) -> None:
        """Serve until :meth:`stop` (every wait bounded by a control period or 20 ms)."""
        period_s = 0.001
        while not self._stop.is_set():
            # real time: the clock runs from the first COMMAND after START (until then the rig waits
            # in the safe command, as the client may take a while to open its dataset)
            ticking = self.realtime and self._rig is not None and (
                self._state == P.STATE_FAULT or (self._state == P.STATE_RUNNING and self._wd_armed))
            if ticking:
                period_s = float(self._rig.control_period_s)
                timeout = max(0.0, min(_IDLE_POLL_S, self._next_tick - time.monotonic()))
            else:
                timeout = _IDLE_POLL_S
            try:
                readable, _, _ = select.select([self._sock], [], [], timeout)
            except (OSError, ValueError):
                break
            if readable:
                for _ in range(256):
                    try:
                        data, addr = self._sock.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break  # ICMP error of an earlier send to a vanished client
                    self._stats["datagrams"] += 1
                    self._handle(data, addr)
            now = time.monotonic()
            self._check_watchdog(now)
            if not ticking and self.realtime and self._state == P.STATE_RUNNING and self._wd_armed:
                ticking = True  # the first COMMAND arrived in this round
                period_s = float(self._rig.control_period_s)
            if ticking and self._state in (P.STATE_RUNNING, P.STATE_FAULT):
                n = 0
                while now >= self._next_tick and n < MAX_CATCH_UP_PERIODS:
                    self._tick()
                    self._next_tick += period_s
                    n += 1
                if now >= self._next_tick:
                    self._stats["overruns"] += 1
                    self._next_tick = now + period_s

    # --- session ------------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        if self._peer is None:
            return
        try:
            self._sock.sendto(data, self._peer)
        except OSError:
            pass  # the client will time out or reconnect; nothing to do on the target side

    def _end_session(self) -> None:
        if self._rig is not None:
            try:
                self._rig.write(SAFE_COMMAND)
            except Exception:  # noqa: BLE001 - safe state regardless
                pass
            self._rig.enter_safe_state()
        self._held = SAFE_COMMAND
        self._state = P.STATE_IDLE

    def _new_session(self, session: int, addr: tuple[str, int], info: dict[str, Any]) -> None:
        self._end_session()
        if self._rig is not None:
            self._rig.close()
        self._rig = self._factory()
        self._peer, self._session = addr, session
        self._stats["sessions"] += 1
        self._state, self._fault, self._fault_text = P.STATE_IDLE, P.FAULT_NONE, ""
        self._k = 0
        self._held = SAFE_COMMAND
        self._last_cmd_seq = -1
        self._acks.clear()
        self._uploads.clear()
        sample = self._rig.read()
        self._truth_keys = tuple(sample.truth or {})
        describe = dict(self._rig.describe())
        params = describe.pop("parameters", None)
        if params is None:
            params = self._rig.parameters.to_dict()
        body = {
            "identity": self._identity or str(describe.get("identity", type(self._rig).__name__)),
            "backend": str(describe.get("backend", "unknown")),
            "seed": describe.get("seed"),
            "describe": describe,
            "parameters": params,
            "truth_keys": list(self._truth_keys),
            "encoders": {name: {"counts_per_rev": spec.counts_per_rev, "counter_bits": spec.counter_bits}
                         for name, spec in self._rig.encoders.items()},
            "client": info,
        }
        self._hello_ack = P.encode_hello_ack(
            session, P.MODE_REALTIME if self.realtime else P.MODE_LOCKSTEP, float(self._rig.control_period_s),
            round(self.watchdog_s * 1000.0), body)

    def _trip(self, code: int, text: str) -> None:
        """Safe state, latch FAULT, report it."""
        if self._rig is not None:
            try:
                self._rig.write(SAFE_COMMAND)
            except Exception:  # noqa: BLE001
                pass
            self._rig.enter_safe_state()
        with self._lock:
            self._held = SAFE_COMMAND
            self._state, self._fault, self._fault_text = P.STATE_FAULT, code, text
            self.fault_log.append(text)
        self._send(P.encode_fault(self._session, self._k, self._state, code, text))

    def _check_watchdog(self, now: float) -> None:
        if self._state == P.STATE_RUNNING and self._wd_armed and now - self._last_cmd_time > self.watchdog_s:
            self._stats["watchdog_trips"] += 1
            self._trip(P.FAULT_WATCHDOG, (
                f"watchdog: no command for {1000.0 * (now - self._last_cmd_time):.0f} ms (limit "
                f"{1000.0 * self.watchdog_s:.0f} ms) at period {self._k}; target in its safe state"))

    # --- messages -----------------------------------------------------------------------------
    def _handle(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            h = P.decode_header(data)
        except P.ProtocolError:
            self._stats["malformed"] += 1
            return
        if h.msg_type == P.MSG_HELLO:
            self._on_hello(h, data, addr)
            return
        if h.session != self._session or addr != self._peer or self._session == 0:
            self._stats["foreign"] += 1
            try:
                self._sock.sendto(P.encode_refuse(h.session, (
                    f"session {h.session} from {addr[0]}:{addr[1]} is not the target's open session "
                    "(closed, superseded by another HELLO, or never opened); send HELLO")), addr)
            except OSError:
                pass
            return
        try:
            h, body = P.decode(data)
        except P.ProtocolError:
            self._stats["malformed"] += 1
            return
        if h.msg_type == P.MSG_COMMAND:
            self._on_command(h.seq, body)
        elif h.msg_type in P.REQUEST_TYPES:
            cached = self._acks.get(h.seq)
            if cached is not None:
                self._send(cached)
                return
            ack = self._on_request(h.msg_type, h.seq, body)
            self._acks[h.seq] = ack
            while len(self._acks) > _ACK_CACHE:
                self._acks.popitem(last=False)
            self._send(ack)
            if h.msg_type == P.MSG_START and self._state == P.STATE_RUNNING:
                self._send_sample()
            if h.msg_type == P.MSG_BYE:
                self._end_session()
                self._session, self._peer = 0, None
        else:
            self._stats["malformed"] += 1

    def _on_hello(self, h: P.Header, data: bytes, addr: tuple[str, int]) -> None:
        if h.version != P.PROTOCOL_VERSION:
            self._stats["refused"] += 1
            text = (f"protocol version mismatch: the client speaks version {h.version}, this target speaks "
                    f"version {P.PROTOCOL_VERSION}")
            try:
                self._sock.sendto(P.encode_refuse(h.session, text), addr)
            except OSError:
                pass
            return
        try:
            _, body = P.decode(data)
        except P.ProtocolError as exc:
            self._stats["malformed"] += 1
            try:
                self._sock.sendto(P.encode_refuse(h.session, f"bad HELLO: {exc}"), addr)
            except OSError:
                pass
            return
        if h.session == 0:
            self._sock.sendto(P.encode_refuse(0, "HELLO with session 0; expected a non-zero session id"), addr)
            return
        if not (h.session == self._session and addr == self._peer):
            self._new_session(h.session, addr, body.info)
        self._send(self._hello_ack)

    def _ack(self, msg_type: int, seq: int, **info: Any) -> bytes:
        return P.encode_ack(self._session, seq, msg_type, self._state, self._fault, info)

    def _on_request(self, msg_type: int, seq: int, body: Any) -> bytes:
        if msg_type == P.MSG_ARM:
            if self._state != P.STATE_RUNNING:
                with self._lock:
                    self._state, self._fault, self._fault_text = P.STATE_ARMED, P.FAULT_NONE, ""
            return self._ack(msg_type, seq, period=self._k)
        if msg_type == P.MSG_START:
            if self._state == P.STATE_ARMED:
                self._state = P.STATE_RUNNING
                self._held = SAFE_COMMAND
                self._last_cmd_seq = self._k - 1
                self._wd_armed = False
                self._next_tick = time.monotonic() + float(self._rig.control_period_s)
            elif self._state != P.STATE_RUNNING:
                return self._ack(msg_type, seq, error=f"START refused in state {P.STATE_NAMES[self._state]}: "
                                 "ARM first", period=self._k)
            return self._ack(msg_type, seq, period=self._k)
        if msg_type in (P.MSG_STOP, P.MSG_BYE):
            self._end_session()
            return self._ack(msg_type, seq, period=self._k)
        if msg_type == P.MSG_STATUS:
            return self._ack(msg_type, seq, **self.status())
        if msg_type == P.MSG_UPLOAD:
            return self._on_upload(seq, body)
        return self._ack(msg_type, seq, error=f"unhandled request {P.MSG_NAMES.get(msg_type)}")

    def _on_upload(self, seq: int, up: P.UploadBody) -> bytes:
        kind = P.DOC_NAMES.get(up.kind)
        if kind is None:
            return self._ack(P.MSG_UPLOAD, seq, error=f"UPLOAD document kind {up.kind}; expected one of "
                             f"{sorted(P.DOC_NAMES)} ({P.DOC_KINDS})")
        buf = self._uploads.setdefault(up.kind, bytearray())
        if up.offset == 0:
            buf.clear()
        if up.offset != len(buf) or up.offset + len(up.chunk) > up.total_bytes:
            return self._ack(P.MSG_UPLOAD, seq, kind=kind, error=(
                f"UPLOAD {kind}: chunk at offset {up.offset} of {len(up.chunk)} bytes; expected offset "
                f"{len(buf)} within {up.total_bytes} bytes"))
        buf.extend(up.chunk)
        if len(buf) < up.total_bytes:
            return self._ack(P.MSG_UPLOAD, seq, kind=kind, received=len(buf), complete=False)
        digest = hashlib.sha256(bytes(buf)).hexdigest()
        if digest != up.sha256.hex():
            self._uploads.pop(up.kind, None)
            return self._ack(P.MSG_UPLOAD, seq, kind=kind, error=(
                f"UPLOAD {kind}: sha256 of the {len(buf)} bytes received is {digest}; the client announced "
                f"{up.sha256.hex()}"))
        with self._lock:
            self.documents[kind] = (bytes(buf), digest)
        self._uploads.pop(up.kind, None)
        return self._ack(P.MSG_UPLOAD, seq, kind=kind, received=len(buf), complete=True, sha256=digest)

    def _on_command(self, seq: int, cmd: P.CommandBody) -> None:
        self._stats["commands"] += 1
        if self._state != P.STATE_RUNNING:
            why = self._fault_text if self._state == P.STATE_FAULT else "ARM and START first"
            self._send(P.encode_fault(self._session, self._k, self._state, self._fault,
                                      f"COMMAND {seq} refused in state {P.STATE_NAMES[self._state]}: {why}"))
            return
        now = time.monotonic()
        if not (math.isfinite(cmd.motor_torque_Nm) and math.isfinite(cmd.drive_torque_Nm)):
            self._trip(P.FAULT_RIG, f"COMMAND {seq}: non-finite torque ({cmd.motor_torque_Nm}, {cmd.drive_torque_Nm})")
            return
        if self.realtime:
            if seq > self._last_cmd_seq:
                if self._last_cmd_seq >= 0:
                    self._stats["missed_commands"] += seq - self._last_cmd_seq - 1
                self._last_cmd_seq = seq
                self._held = RigCommand(cmd.motor_torque_Nm, cmd.drive_torque_Nm)
                if not self._wd_armed:
                    self._next_tick = now  # the clock starts: this command is applied at once
                self._last_cmd_time, self._wd_armed = now, True
            elif seq == self._last_cmd_seq:
                self._stats["duplicate_commands"] += 1
            else:
                self._stats["stale_commands"] += 1
            return
        # lock-step
        if seq == self._k:
            self._last_cmd_seq = seq
            self._last_cmd_time, self._wd_armed = now, True
            self._held = RigCommand(cmd.motor_torque_Nm, cmd.drive_torque_Nm)
            self._step()
        elif seq == self._k - 1 and self._last_sample:
            self._stats["duplicate_commands"] += 1
            self._last_cmd_time = now
            self._send(self._last_sample)
        elif seq < self._k:
            self._stats["stale_commands"] += 1
        else:
            self._trip(P.FAULT_SEQUENCE, f"sequence: COMMAND for period {seq} while the target is at period "
                       f"{self._k} (lock-step takes period {self._k} next)")

    def _step(self) -> None:
        """Apply the held command for one control period, then send the new sample."""
        try:
            self._rig.write(self._held)
            self._rig.advance()
        except RigError as exc:
            self._k += 1
            self._trip(P.FAULT_RIG, f"rig: {exc}")
            return
        self._k += 1
        self._send_sample()

    def _tick(self) -> None:
        if self._state == P.STATE_FAULT:
            if self._fault == P.FAULT_RIG:
                return  # the rig itself failed: nothing left to integrate
            self._held = SAFE_COMMAND
        self._step()

    def _send_sample(self) -> None:
        s = self._rig.read()
        truth = s.truth or {}
        data = P.encode_sample(self._session, self._k, float(s.t_s), self._last_cmd_seq, self._state, self._fault,
                               (int(s.flywheel_counts), int(s.load_counts), int(s.motor_counts)),
                               tuple(float(truth[k]) for k in self._truth_keys))
        self._last_sample = data
        self._stats["samples_sent"] += 1
        self._send(data)


__all__ = ["MAX_CATCH_UP_PERIODS", "SimTargetServer", "WATCHDOG_DEFAULT_S"]
