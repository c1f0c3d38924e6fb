"""The dhcvt target protocol: binary UDP datagrams between ``RemoteRig`` and a real-time target.

Byte layout, message types, sequence-number rules and the fault handling are documented in
``acquisition/remote/PROTOCOL.md``; this module is the single place that packs and unpacks them
(``struct``, network byte order). Every datagram is one :data:`HEADER` followed by the body of
its type. A decoder never trusts a length: a short, long or malformed datagram raises
:class:`ProtocolError` naming the message type and what was expected.

Examples
--------
>>> data = encode_command(1234, 7, 0.5, -1.0)
>>> header, command = decode(data)
>>> header.msg_type == MSG_COMMAND, header.seq, command
(True, 7, CommandBody(motor_torque_Nm=0.5, drive_torque_Nm=-1.0))
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from dhcvt.acquisition.errors import RigError

#: Protocol version spoken by this module (header byte 4). Peers of another version are refused.
PROTOCOL_VERSION = 1
MAGIC = b"DHCV"
#: Largest datagram either side sends (fits a loopback/LAN UDP payload with room to spare).
MAX_DATAGRAM_BYTES = 60000
#: Largest document chunk in one UPLOAD datagram, bytes.
UPLOAD_CHUNK_BYTES = 32768

#: magic(4s) version(B) type(B) flags(H) session(I) seq(I) = 16 bytes.
HEADER = struct.Struct("!4sBBHII")

MSG_HELLO = 0x01
MSG_HELLO_ACK = 0x02
MSG_REFUSE = 0x03
MSG_ARM = 0x10
MSG_START = 0x11
MSG_STOP = 0x12
MSG_STATUS = 0x13
MSG_UPLOAD = 0x14
MSG_BYE = 0x15
MSG_ACK = 0x20
MSG_COMMAND = 0x30
MSG_SAMPLE = 0x31
MSG_FAULT = 0x32

MSG_NAMES = {
    MSG_HELLO: "HELLO", MSG_HELLO_ACK: "HELLO_ACK", MSG_REFUSE: "REFUSE", MSG_ARM: "ARM",
    MSG_START: "START", MSG_STOP: "STOP", MSG_STATUS: "STATUS", MSG_UPLOAD: "UPLOAD", MSG_BYE: "BYE",
    MSG_ACK: "ACK", MSG_COMMAND: "COMMAND", MSG_SAMPLE: "SAMPLE", MSG_FAULT: "FAULT",
}
#: Requests the client retransmits until it gets an ACK (the target answers duplicates again).
REQUEST_TYPES = (MSG_ARM, MSG_START, MSG_STOP, MSG_STATUS, MSG_UPLOAD, MSG_BYE)

STATE_IDLE = 0
STATE_ARMED = 1
STATE_RUNNING = 2
STATE_FAULT = 3
STATE_NAMES = {STATE_IDLE: "idle", STATE_ARMED: "armed", STATE_RUNNING: "running", STATE_FAULT: "fault"}

MODE_LOCKSTEP = 0
MODE_REALTIME = 1
MODE_NAMES = {MODE_LOCKSTEP: "lock-step", MODE_REALTIME: "real-time"}

FAULT_NONE = 0
FAULT_WATCHDOG = 1
FAULT_SEQUENCE = 2
FAULT_RIG = 3
FAULT_OVERRUN = 4
FAULT_NAMES = {FAULT_NONE: "none", FAULT_WATCHDOG: "watchdog", FAULT_SEQUENCE: "sequence",
               FAULT_RIG: "rig", FAULT_OVERRUN: "overrun"}

DOC_COMPENSATOR = 1
DOC_FRICTION = 2
DOC_KINDS = {"compensator": DOC_COMPENSATOR, "friction": DOC_FRICTION}
DOC_NAMES = {v: k for k, v in DOC_KINDS.items()}

_COMMAND = struct.Struct("!dd")
#: t_s(d) command_seq(I) state(B) fault(B) n_truth(H) flywheel, load, motor counts (3Q).
_SAMPLE = struct.Struct("!dIBBH3Q")
_ACK = struct.Struct("!BBHI")  # request type, state, fault code, JSON length
_FAULT = struct.Struct("!BHI")  # state, fault code, text length
_HELLO = struct.Struct("!I")  # JSON length
_HELLO_ACK = struct.Struct("!BdHI")  # mode, control period s, watchdog ms, JSON length
_REFUSE = struct.Struct("!BI")  # target's protocol version, text length
_UPLOAD = struct.Struct("!BII32s")  # kind, total bytes, offset, sha256 of the whole document


class ProtocolError(RigError):
    """A datagram that does not follow the protocol (message names the type and the defect)."""


@dataclass(frozen=True)
class Header:
    """The fixed 16-byte header of every datagram."""

    version: int
    msg_type: int
    flags: int
    session: int
    seq: int

    @property
    def type_name(self) -> str:
        return MSG_NAMES.get(self.msg_type, f"0x{self.msg_type:02x}")


@dataclass(frozen=True)
class CommandBody:
    """COMMAND: actuator commands held for the period ``header.seq``."""

    motor_torque_Nm: float
    drive_torque_Nm: float


@dataclass(frozen=True)
class SampleBody:
    """SAMPLE: sensors at the start of period ``header.seq`` (target time ``t_s``)."""

    t_s: float
    command_seq: int
    state: int
    fault: int
    flywheel_counts: int
    load_counts: int
    motor_counts: int
    truth: tuple[float, ...]


@dataclass(frozen=True)
class AckBody:
    """ACK of a request (``header.seq`` echoes the request's)."""

    request_type: int
    state: int
    fault: int
    info: dict[str, Any]


@dataclass(frozen=True)
class FaultBody:
    """FAULT: the target is in its safe state because of ``fault``; ``text`` says why."""

    state: int
    fault: int
    text: str


@dataclass(frozen=True)
class HelloBody:
    """HELLO: the client's identity (JSON object)."""

    info: dict[str, Any]


@dataclass(frozen=True)
class HelloAckBody:
    """HELLO_ACK: mode, control period, watchdog and the rig identity (JSON object)."""

    mode: int
    control_period_s: float
    watchdog_ms: int
    info: dict[str, Any]


@dataclass(frozen=True)
class RefuseBody:
    """REFUSE: the target will not talk to this peer; ``target_version`` is the one it speaks."""

    target_version: int
    text: str


@dataclass(frozen=True)
class UploadBody:
    """UPLOAD: one chunk of a document of ``total_bytes`` bytes at ``offset``."""

    kind: int
    total_bytes: int
    offset: int
    sha256: bytes
    chunk: bytes


def _header(msg_type: int, session: int, seq: int, flags: int = 0, version: int = PROTOCOL_VERSION) -> bytes:
    return HEADER.pack(MAGIC, version, msg_type, flags, session & 0xFFFFFFFF, seq & 0xFFFFFFFF)


def _json_bytes(obj: Mapping[str, Any]) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _checked(data: bytes, what: str) -> bytes:
    if len(data) > MAX_DATAGRAM_BYTES:
        raise ProtocolError(f"{what}: datagram of {len(data)} bytes exceeds MAX_DATAGRAM_BYTES={MAX_DATAGRAM_BYTES}")
    return data


def encode_hello(session: int, info: Mapping[str, Any], *, version: int = PROTOCOL_VERSION) -> bytes:
    """HELLO of a client choosing ``session`` (non-zero); ``version`` only differs in tests."""
    body = _json_bytes(info)
    return _checked(_header(MSG_HELLO, session, 0, version=version) + _HELLO.pack(len(body)) + body, "HELLO")


def encode_hello_ack(session: int, mode: int, control_period_s: float, watchdog_ms: int,
                     info: Mapping[str, Any], *, version: int = PROTOCOL_VERSION) -> bytes:
    """HELLO_ACK carrying the rig identity and parameters in ``info``."""
    body = _json_bytes(info)
    return _checked(_header(MSG_HELLO_ACK, session, 0, version=version)
                    + _HELLO_ACK.pack(mode, control_period_s, watchdog_ms, len(body)) + body, "HELLO_ACK")


def encode_refuse(session: int, text: str) -> bytes:
    """REFUSE with the target's own :data:`PROTOCOL_VERSION` and a reason."""
    body = text.encode("utf-8")[:4000]
    return _header(MSG_REFUSE, session, 0) + _REFUSE.pack(PROTOCOL_VERSION, len(body)) + body


def encode_request(msg_type: int, session: int, seq: int, body: bytes = b"") -> bytes:
    """ARM/START/STOP/STATUS/BYE (empty body) or UPLOAD (see :func:`encode_upload`)."""
    if msg_type not in REQUEST_TYPES:
        raise ProtocolError(f"encode_request: message type 0x{msg_type:02x} is not a request; expected one of "
                            f"{[MSG_NAMES[t] for t in REQUEST_TYPES]}")
    return _checked(_header(msg_type, session, seq) + body, MSG_NAMES[msg_type])


def encode_upload(session: int, seq: int, kind: int, total_bytes: int, offset: int, sha256: bytes,
                  chunk: bytes) -> bytes:
    """UPLOAD of ``chunk`` (≤ :data:`UPLOAD_CHUNK_BYTES`) at ``offset`` of a document."""
    if len(chunk) > UPLOAD_CHUNK_BYTES:
        raise ProtocolError(f"UPLOAD: chunk of {len(chunk)} bytes exceeds UPLOAD_CHUNK_BYTES={UPLOAD_CHUNK_BYTES}")
    return encode_request(MSG_UPLOAD, session, seq, _UPLOAD.pack(kind, total_bytes, offset, sha256) + chunk)


def encode_ack(session: int, seq: int, request_type: int, state: int, fault: int,
               info: Mapping[str, Any] | None = None) -> bytes:
    """ACK of request ``seq`` with the target state and a JSON ``info`` object."""
    body = _json_bytes(info or {})
    return _checked(_header(MSG_ACK, session, seq) + _ACK.pack(request_type, state, fault, len(body)) + body, "ACK")


def encode_command(session: int, seq: int, motor_torque_Nm: float, drive_torque_Nm: float) -> bytes:
    """COMMAND for period ``seq`` (32 bytes)."""
    return _header(MSG_COMMAND, session, seq) + _COMMAND.pack(motor_torque_Nm, drive_torque_Nm)


def encode_sample(session: int, seq: int, t_s: float, command_seq: int, state: int, fault: int,
                  counts: Sequence[int], truth: Sequence[float] = ()) -> bytes:
    """SAMPLE of period ``seq``: target time, last applied command, state, counts, truth values."""
    return _checked(
        _header(MSG_SAMPLE, session, seq)
        + _SAMPLE.pack(t_s, command_seq & 0xFFFFFFFF, state, fault, len(truth), *counts)
        + struct.pack(f"!{len(truth)}d", *truth),
        "SAMPLE",
    )


def encode_fault(session: int, seq: int, state: int, fault: int, text: str) -> bytes:
    """FAULT report (asynchronous, also the answer to a COMMAND while faulted)."""
    body = text.encode("utf-8")[:4000]
    return _header(MSG_FAULT, session, seq) + _FAULT.pack(state, fault, len(body)) + body


def decode_header(data: bytes) -> Header:
    """The header of a datagram (any version: the version is checked by the caller)."""
    if len(data) < HEADER.size:
        raise ProtocolError(f"datagram of {len(data)} bytes is shorter than the {HEADER.size}-byte header")
    magic, version, msg_type, flags, session, seq = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError(f"datagram magic {magic!r}; expected {MAGIC!r}")
    return Header(version, msg_type, flags, session, seq)


def _unpack(st: struct.Struct, data: bytes, name: str) -> tuple:
    if len(data) < HEADER.size + st.size:
        raise ProtocolError(f"{name}: datagram of {len(data)} bytes; expected at least {HEADER.size + st.size}")
    return st.unpack_from(data, HEADER.size)


def _tail(data: bytes, start: int, length: int, name: str) -> bytes:
    if len(data) != start + length:
        raise ProtocolError(f"{name}: datagram of {len(data)} bytes; its length fields say {start + length}")
    return data[start:]


def _json_obj(raw: bytes, name: str) -> dict[str, Any]:
    try:
        obj = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise ProtocolError(f"{name}: body is not UTF-8 JSON ({exc})") from None
    if not isinstance(obj, dict):
        raise ProtocolError(f"{name}: body is JSON {type(obj).__name__}; expected an object")
    return obj


def decode(data: bytes) -> tuple[Header, Any]:
    """Header and body object of a datagram of this protocol version.

    Raises
    ------
    ProtocolError
        Bad magic, a version other than :data:`PROTOCOL_VERSION` (except for HELLO and REFUSE,
        whose layout is the same in every version so that a mismatch can be reported), an
        unknown type or a body of the wrong length.
    """
    h = decode_header(data)
    name = h.type_name
    if h.version != PROTOCOL_VERSION and h.msg_type not in (MSG_HELLO, MSG_REFUSE, MSG_HELLO_ACK):
        raise ProtocolError(f"{name}: protocol version {h.version}; expected {PROTOCOL_VERSION}")
    off = HEADER.size
    t = h.msg_type
    if t == MSG_COMMAND:
        motor, drive = _unpack(_COMMAND, data, name)
        _tail(data, off + _COMMAND.size, 0, name)
        return h, CommandBody(motor, drive)
    if t == MSG_SAMPLE:
        t_s, cseq, state, fault, n_truth, cf, cl, cm = _unpack(_SAMPLE, data, name)
        start = off + _SAMPLE.size
        _tail(data, start, 8 * n_truth, name)
        truth = struct.unpack_from(f"!{n_truth}d", data, start)
        return h, SampleBody(t_s, cseq, state, fault, cf, cl, cm, truth)
    if t == MSG_ACK:
        rtype, state, fault, n = _unpack(_ACK, data, name)
        raw = _tail(data, off + _ACK.size, n, name)
        return h, AckBody(rtype, state, fault, _json_obj(raw, name))
    if t == MSG_FAULT:
        state, fault, n = _unpack(_FAULT, data, name)
        raw = _tail(data, off + _FAULT.size, n, name)
        return h, FaultBody(state, fault, raw.decode("utf-8", "replace"))
    if t == MSG_HELLO:
        (n,) = _unpack(_HELLO, data, name)
        return h, HelloBody(_json_obj(_tail(data, off + _HELLO.size, n, name), name))
    if t == MSG_HELLO_ACK:
        mode, period_s, wd_ms, n = _unpack(_HELLO_ACK, data, name)
        raw = _tail(data, off + _HELLO_ACK.size, n, name)
        return h, HelloAckBody(mode, period_s, wd_ms, _json_obj(raw, name))
    if t == MSG_REFUSE:
        version, n = _unpack(_REFUSE, data, name)
        raw = _tail(data, off + _REFUSE.size, n, name)
        return h, RefuseBody(version, raw.decode("utf-8", "replace"))
    if t == MSG_UPLOAD:
        kind, total, offset, digest = _unpack(_UPLOAD, data, name)
        return h, UploadBody(kind, total, offset, digest, data[off + _UPLOAD.size:])
    if t in REQUEST_TYPES:
        _tail(data, off, 0, name)
        return h, None
    raise ProtocolError(f"unknown message type 0x{t:02x}; expected one of {sorted(MSG_NAMES)}")


__all__ = [name for name in dir() if name.isupper() and not name.startswith("_")] + [
    "AckBody", "CommandBody", "FaultBody", "Header", "HelloAckBody", "HelloBody", "ProtocolError",
    "RefuseBody", "SampleBody", "UploadBody", "decode", "decode_header", "encode_ack", "encode_command",
    "encode_fault", "encode_hello", "encode_hello_ack", "encode_refuse", "encode_request", "encode_sample",
    "encode_upload",
]
