"""``RemoteRig``: the :class:`acquisition.rig.Rig` protocol over the network to a real-time target.

The target is a real rig controller or ``dhcvt serve-sim``; the wire protocol is in
``acquisition/remote/PROTOCOL.md``. One control period of the run loop maps to::

    read()     -> the newest accepted SAMPLE (first call: ARM + START, wait for the first sample)
    write(c)   -> held locally
    advance()  -> COMMAND(seq = period of the current sample, c), then wait for a newer SAMPLE

Link faults, detected by sequence number (counters in :attr:`RemoteRig.link_stats`):

* a SAMPLE whose period was already received (duplicate) or that is older than the newest one
  received (late / reordered) is ignored and counted;
* a jump in the received sample periods is counted as dropped samples; a jump of more than
  ``max_gap_periods`` missing periods raises :class:`~acquisition.errors.RigError`;
* a COMMAND (or request) not answered within ``retransmit_s`` is sent again (the target answers
  a duplicate COMMAND with its cached SAMPLE and ignores it otherwise);
* no new SAMPLE for ``timeout_s`` (the client-side watchdog), a refused or lost connection, or
  a FAULT report of the target raises ``RigError``; the run loop then puts the rig in its safe
  state and closes the dataset ``aborted`` with the reason.
"""

from __future__ import annotations

import hashlib
import math
import os
import secrets
import select
import socket
import time
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.rig import SAFE_COMMAND, EncoderSpec, RigCommand, RigSample
from dhcvt.acquisition.remote import protocol as P
from dhcvt.hysteresis.errors import InvalidParameterError

TIMEOUT_DEFAULT_S = 0.5
RETRANSMIT_DEFAULT_S = 0.02
MAX_GAP_DEFAULT_PERIODS = 10
_RECENT_WINDOW = 256


def parse_address(address: str | tuple[str, int]) -> tuple[str, int]:
    """``'HOST:PORT'`` (or a ``(host, port)`` pair) → ``(host, port)``.

    Raises
    ------
    InvalidParameterError
        When the text is not ``HOST:PORT`` with a port in 1..65535.
    """
    if isinstance(address, tuple) and len(address) == 2:
        host, port_text = address
    elif isinstance(address, str):
        host, sep, port_text = address.strip().rpartition(":")
        if not sep:
            raise InvalidParameterError(f"address {address!r}: expected HOST:PORT, e.g. 127.0.0.1:5555")
    else:
        raise InvalidParameterError(f"address {address!r}: expected 'HOST:PORT' or a (host, port) pair")
    host = str(host).strip().strip("[]")
    try:
        port = int(port_text)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"address {address!r}: port {port_text!r} is not an integer") from None
    if not host or not 1 <= port <= 65535:
        raise InvalidParameterError(f"address {address!r}: expected a host and a port in 1..65535")
    return host, port


class RemoteRig:
    """Client of a real-time target (or ``dhcvt serve-sim``) implementing :class:`acquisition.rig.Rig`.

    Parameters
    ----------
    address : str or (str, int)
        ``'HOST:PORT'`` of the target.
    timeout_s : float
        Client watchdog: longest wait for a new SAMPLE (and for a request's ACK), s.
    retransmit_s : float
        Resend an unanswered COMMAND or request after this long, s.
    max_gap_periods : int
        Most consecutive sample periods that may be lost before it is a fault.
    connect_timeout_s : float
        Longest wait for the handshake, s.
    protocol_version : int
        Version announced in HELLO (only tests set another one).

    Raises
    ------
    RigError
        When the target does not answer the handshake, refuses it (e.g. another protocol version:
        the message names both) or sends parameters that are not a valid ``RigParams``.
    """

    backend = "remote"

    def __init__(
        self,
        address: str | tuple[str, int],
        *,
        timeout_s: float = TIMEOUT_DEFAULT_S,
        retransmit_s: float = RETRANSMIT_DEFAULT_S,
        max_gap_periods: int = MAX_GAP_DEFAULT_PERIODS,
        connect_timeout_s: float = 2.0,
        protocol_version: int = P.PROTOCOL_VERSION,
    ) -> None:
        for name, value in (("timeout_s", timeout_s), ("retransmit_s", retransmit_s),
                            ("connect_timeout_s", connect_timeout_s)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidParameterError(f"RemoteRig: {name} must be a positive number of seconds, got {value!r}")
        if not (isinstance(max_gap_periods, int) and max_gap_periods >= 0):
            raise InvalidParameterError(f"RemoteRig: max_gap_periods must be an int >= 0, got {max_gap_periods!r}")
        self._host, self._port = parse_address(address)
        self._address = f"{self._host}:{self._port}"
        self._timeout_s = float(timeout_s)
        self._retransmit_s = float(min(retransmit_s, timeout_s))
        self._max_gap = int(max_gap_periods)
        self._session = secrets.randbits(32) | 1
        self._req_seq = 0
        self._acks: dict[int, P.AckBody] = {}
        self._closed = False
        self._running = False
        self._command = SAFE_COMMAND
        self._rx_max = -1
        self._recent: deque[int] = deque(maxlen=_RECENT_WINDOW)
        self._recent_set: set[int] = set()
        self._newest: tuple[int, P.SampleBody] | None = None
        self._cur_seq = -1
        self._sample: RigSample | None = None
        self._fault_text: str | None = None
        self._connected = False
        self.link_stats: dict[str, int] = dict.fromkeys(
            ("samples_received", "duplicate_samples", "late_samples", "dropped_samples", "skipped_samples",
             "retransmits", "malformed", "foreign"), 0)
        try:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.connect((self._host, self._port))  # so ICMP "port unreachable" surfaces as an error
        except OSError as exc:
            raise RigError(f"RemoteRig: cannot open UDP to {self._address}: {exc}") from None
        self._sock.setblocking(False)
        try:
            self._handshake(float(connect_timeout_s), int(protocol_version))
        except BaseException:
            self._sock.close()
            self._closed = True
            raise
        self._connected = True

    # --- handshake ----------------------------------------------------------------------------
    def _handshake(self, timeout_s: float, version: int) -> None:
        from dhcvt.acquisition.rig_params import RigParams

        hello = P.encode_hello(self._session, {"client": "dhcvt RemoteRig", "pid": os.getpid()}, version=version)
        deadline = time.monotonic() + timeout_s
        ack: P.HelloAckBody | None = None
        while ack is None:
            self._send(hello)
            resend_at = min(deadline, time.monotonic() + max(0.1, self._retransmit_s))
            while ack is None:
                data = self._recv_until(resend_at)
                if data is None:
                    break
                try:
                    h = P.decode_header(data)
                except P.ProtocolError:
                    self.link_stats["malformed"] += 1
                    continue
                if h.session != self._session:
                    self.link_stats["foreign"] += 1
                    continue
                if h.msg_type == P.MSG_REFUSE:
                    _, body = P.decode(data)
                    raise RigError(f"RemoteRig: target {self._address} refused the connection: {body.text} "
                                   f"(target protocol version {body.target_version}, client version {version})")
                if h.msg_type != P.MSG_HELLO_ACK:
                    continue
                if h.version != version:
                    raise RigError(f"RemoteRig: target {self._address} speaks protocol version {h.version}; this "
                                   f"client speaks version {version}")
                _, ack = P.decode(data)
            if ack is None and time.monotonic() >= deadline:
                raise RigError(f"RemoteRig: no handshake answer from {self._address} within {timeout_s} s "
                               "(is `dhcvt serve-sim` or the target running there?)")
        info = ack.info
        try:
            self._params = RigParams.from_dict(info["parameters"], source=f"target {self._address} handshake")
        except (KeyError, TypeError, ValueError) as exc:
            raise RigError(f"RemoteRig: target {self._address} sent no valid rig parameters: {exc}") from None
        self._info = info
        self._mode = int(ack.mode)
        self._period_s = float(ack.control_period_s)
        self._watchdog_ms = int(ack.watchdog_ms)
        self._truth_keys = tuple(str(k) for k in info.get("truth_keys", ()))
        encoders = info.get("encoders")
        if isinstance(encoders, Mapping):
            self._encoders = {str(k): EncoderSpec(int(v["counts_per_rev"]), int(v["counter_bits"]))
                              for k, v in encoders.items()}
        else:
            self._encoders = dict(self._params.encoders)

    # --- transport ----------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        try:
            self._sock.send(data)
        except ConnectionRefusedError:
            raise self._refused() from None
        except OSError as exc:
            raise RigError(f"RemoteRig: sending to target {self._address} failed: {exc}") from None

    def _refused(self) -> RigError:
        if not self._connected:
            return RigError(f"RemoteRig: no target listening at {self._address} (port unreachable); is "
                            "`dhcvt serve-sim` or the target running there?")
        return RigError(f"RemoteRig: connection to target {self._address} lost (port unreachable: the target is "
                        "not listening any more)")

    def _recv_until(self, deadline: float) -> bytes | None:
        """One datagram, or ``None`` when ``deadline`` (monotonic s) passes first."""
        while True:
            try:
                return self._sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                pass
            except ConnectionRefusedError:
                raise self._refused() from None
            except OSError as exc:
                raise RigError(f"RemoteRig: receiving from target {self._address} failed: {exc}") from None
            wait = deadline - time.monotonic()
            if wait <= 0:
                return None
            try:
                select.select([self._sock], [], [], wait)
            except (OSError, ValueError) as exc:
                raise RigError(f"RemoteRig: waiting on target {self._address} failed: {exc}") from None

    def _dispatch(self, data: bytes) -> None:
        """Account for one datagram: samples by sequence number, ACKs by request, faults raise."""
        try:
            h, body = P.decode(data)
        except P.ProtocolError:
            self.link_stats["malformed"] += 1
            return
        if h.session != self._session:
            self.link_stats["foreign"] += 1
            return
        t = h.msg_type
        if t == P.MSG_SAMPLE:
            seq = h.seq
            if seq > self._rx_max:
                if self._rx_max >= 0:
                    lost = seq - self._rx_max - 1
                    if lost > 0:
                        self.link_stats["dropped_samples"] += lost
                        if lost > self._max_gap:
                            raise RigError(
                                f"RemoteRig: sample sequence gap: {lost} periods missing between {self._rx_max} and "
                                f"{seq} (max_gap_periods={self._max_gap}); link from {self._address} too lossy")
                self._rx_max = seq
                self._remember(seq)
                self.link_stats["samples_received"] += 1
                if body.state == P.STATE_FAULT or body.fault != P.FAULT_NONE:
                    raise RigError(f"RemoteRig: target {self._address} fault "
                                   f"({P.FAULT_NAMES.get(body.fault, body.fault)}) at period {seq}: "
                                   f"{self._fault_text or 'target in its safe state'}")
                self._newest = (seq, body)
            elif seq in self._recent_set:
                self.link_stats["duplicate_samples"] += 1
            else:  # older than the newest and not among the recent ones: reordered or delayed
                self.link_stats["late_samples"] += 1
                if self._rx_max - seq < _RECENT_WINDOW:  # inside the window it was counted dropped
                    self.link_stats["dropped_samples"] -= 1
                    self._remember(seq)
        elif t == P.MSG_ACK:
            self._acks[h.seq] = body
        elif t == P.MSG_FAULT:
            self._fault_text = body.text
            if self._running:
                raise RigError(f"RemoteRig: target {self._address} reports "
                               f"{P.FAULT_NAMES.get(body.fault, body.fault)} fault (state "
                               f"{P.STATE_NAMES.get(body.state, body.state)}): {body.text}")
        elif t == P.MSG_REFUSE:
            raise RigError(f"RemoteRig: target {self._address} refused: {body.text}")
        else:
            self.link_stats["malformed"] += 1

    def _remember(self, seq: int) -> None:
        if len(self._recent) == self._recent.maxlen:
            self._recent_set.discard(self._recent[0])
        self._recent.append(seq)
        self._recent_set.add(seq)

    def _request(self, msg_type: int, body: bytes = b"", *, timeout_s: float | None = None,
                 raise_error: bool = True) -> P.AckBody:
        """Send a request and retransmit until its ACK (bounded by ``timeout_s``)."""
        self._check_open()
        self._req_seq += 1
        seq = self._req_seq
        data = P.encode_request(msg_type, self._session, seq, body)
        return self._await_ack(data, seq, msg_type, self._timeout_s if timeout_s is None else timeout_s, raise_error)

    def _await_ack(self, data: bytes, seq: int, msg_type: int, timeout_s: float, raise_error: bool) -> P.AckBody:
        deadline = time.monotonic() + timeout_s
        first = True
        while True:
            if not first:
                self.link_stats["retransmits"] += 1
            first = False
            self._send(data)
            resend_at = min(deadline, time.monotonic() + self._retransmit_s)
            while seq not in self._acks:
                got = self._recv_until(resend_at)
                if got is None:
                    break
                self._dispatch(got)
            if seq in self._acks:
                ack = self._acks.pop(seq)
                if raise_error and "error" in ack.info:
                    raise RigError(f"RemoteRig: target {self._address} rejected {P.MSG_NAMES[msg_type]}: "
                                   f"{ack.info['error']}")
                return ack
            if time.monotonic() >= deadline:
                raise RigError(f"RemoteRig: no answer from target {self._address} to {P.MSG_NAMES[msg_type]} within "
                               f"{timeout_s} s (connection lost?)")

    def _wait_sample(self, min_seq: int, command: bytes | None, what: str) -> None:
        """Receive until a sample of period ≥ ``min_seq`` is the newest; resend ``command`` meanwhile."""
        deadline = time.monotonic() + self._timeout_s
        while self._newest is None or self._newest[0] < min_seq:
            resend_at = min(deadline, time.monotonic() + self._retransmit_s)
            got = self._recv_until(resend_at)
            if got is not None:
                self._dispatch(got)
                continue
            if time.monotonic() >= deadline:
                raise RigError(f"RemoteRig: no sample from target {self._address} for {self._timeout_s} s "
                               f"({what}); connection lost or target stopped")
            if command is not None:
                self.link_stats["retransmits"] += 1
                self._send(command)
        if self._mode == P.MODE_REALTIME:
            while True:  # take the newest sample already queued
                got = self._recv_until(0.0)
                if got is None:
                    break
                self._dispatch(got)
        seq, body = self._newest
        if self._cur_seq >= 0 and seq > self._cur_seq + 1:
            self.link_stats["skipped_samples"] += seq - self._cur_seq - 1
        self._cur_seq = seq
        self._sample = RigSample(
            t_s=body.t_s, flywheel_counts=body.flywheel_counts, load_counts=body.load_counts,
            motor_counts=body.motor_counts, truth=dict(zip(self._truth_keys, body.truth)),
        )

    def _check_open(self) -> None:
        if self._closed:
            raise RigError(f"RemoteRig({self._address}): the rig is closed")

    # --- Rig protocol -------------------------------------------------------------------------
    @property
    def control_period_s(self) -> float:
        return self._period_s

    @property
    def encoders(self) -> Mapping[str, EncoderSpec]:
        return self._encoders

    @property
    def parameters(self) -> Any:
        """The target's rig parameters (an ``acquisition.rig_params.RigParams`` from the handshake)."""
        return self._params

    @property
    def mode(self) -> str:
        """``'lock-step'`` or ``'real-time'`` (as the target announced)."""
        return P.MODE_NAMES.get(self._mode, str(self._mode))

    def start(self) -> None:
        """ARM and START the target, wait for the first sample (``read`` does this when needed)."""
        self._check_open()
        self._fault_text = None
        self._request(P.MSG_ARM)
        ack = self._request(P.MSG_START)
        self._running = True
        try:
            self._wait_sample(int(ack.info.get("period", 0)), None, "first sample after START")
        except BaseException:
            self._running = False
            raise

    def read(self) -> RigSample:
        """The newest sample (starts the target on the first call)."""
        self._check_open()
        if not self._running:
            self.start()
        return self._sample

    def write(self, command: RigCommand) -> None:
        """Hold ``command`` for the current period (sent by :meth:`advance`)."""
        self._check_open()
        if not isinstance(command, RigCommand):
            raise TypeError(f"RemoteRig.write: expected a RigCommand, got {type(command).__name__}")
        for name in ("motor_torque_Nm", "drive_torque_Nm"):
            v = getattr(command, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"RemoteRig.write: command.{name} must be a finite number, got {v!r}")
        self._command = command

    def advance(self) -> None:
        """Send the command of the current period and wait for the next sample."""
        self._check_open()
        if not self._running:
            raise RigError(f"RemoteRig({self._address}).advance: the target is not running (call read() first)")
        seq = self._cur_seq
        data = P.encode_command(self._session, seq, float(self._command.motor_torque_Nm),
                                float(self._command.drive_torque_Nm))
        self._send(data)
        self._wait_sample(seq + 1, data, f"waiting for period {seq + 1}")

    def enter_safe_state(self) -> None:
        """Safe command held; STOP sent to the target (best effort). Never raises."""
        self._command = SAFE_COMMAND
        if self._closed or not self._running:
            return
        self._running = False
        try:
            self._request(P.MSG_STOP, timeout_s=min(0.2, self._timeout_s), raise_error=False)
        except Exception:  # noqa: BLE001 - the target's own watchdog covers a lost STOP
            pass

    def status(self) -> dict[str, Any]:
        """The target's STATUS: state, fault, period, held command, documents, counters."""
        return dict(self._request(P.MSG_STATUS).info)

    def upload_document(self, kind: str, document: bytes | str) -> str:
        """Upload an opaque document to the target; returns its sha256 (hex) as acknowledged.

        Parameters
        ----------
        kind : {'compensator', 'friction'}
            Which document (``dhcvt fit hysteresis`` / ``dhcvt fit friction`` JSON).
        document : bytes or str
            The file's content (str is encoded as UTF-8).

        Raises
        ------
        RigError
            When the target rejects a chunk or acknowledges another sha256.
        """
        if kind not in P.DOC_KINDS:
            raise InvalidParameterError(f"RemoteRig.upload_document: kind {kind!r}; expected one of {sorted(P.DOC_KINDS)}")
        data = document.encode("utf-8") if isinstance(document, str) else bytes(document)
        digest = hashlib.sha256(data).digest()
        offsets = range(0, max(len(data), 1), P.UPLOAD_CHUNK_BYTES)
        ack = None
        for off in offsets:
            self._check_open()
            self._req_seq += 1
            chunk = data[off:off + P.UPLOAD_CHUNK_BYTES]
            msg = P.encode_upload(self._session, self._req_seq, P.DOC_KINDS[kind], len(data), off, digest, chunk)
            ack = self._await_ack(msg, self._req_seq, P.MSG_UPLOAD, self._timeout_s, True)
        if ack is None or not ack.info.get("complete") or ack.info.get("sha256") != digest.hex():
            raise RigError(f"RemoteRig: target {self._address} did not acknowledge the {kind} document with sha256 "
                           f"{digest.hex()}; got {None if ack is None else ack.info}")
        return digest.hex()

    def upload_file(self, kind: str, path: str | os.PathLike[str]) -> str:
        """:meth:`upload_document` of a file's bytes (compensator or friction JSON)."""
        return self.upload_document(kind, Path(path).read_bytes())

    def describe(self) -> dict[str, Any]:
        info = self._info
        return {
            "backend": self.backend,
            "identity": str(info.get("identity", "unknown target")),
            "address": self._address,
            "protocol_version": P.PROTOCOL_VERSION,
            "mode": self.mode,
            "watchdog_ms": self._watchdog_ms,
            "seed": info.get("seed"),
            "target": dict(info.get("describe") or {}),
            "parameter_hash": self._params.parameter_hash(),
            "parameters": self._params.to_dict(),
        }

    def close(self) -> None:
        """Safe state, BYE (best effort), close the socket. Idempotent."""
        if self._closed:
            return
        self.enter_safe_state()
        try:
            self._request(P.MSG_BYE, timeout_s=min(0.2, self._timeout_s), raise_error=False)
        except Exception:  # noqa: BLE001 - closing must not fail
            pass
        self._closed = True
        self._sock.close()

    def __enter__(self) -> "RemoteRig":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["MAX_GAP_DEFAULT_PERIODS", "RETRANSMIT_DEFAULT_S", "RemoteRig", "TIMEOUT_DEFAULT_S", "parse_address"]
