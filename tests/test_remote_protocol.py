"""Target protocol byte layout (acquisition/remote/PROTOCOL.md): round trips and malformed datagrams."""

from __future__ import annotations

import hashlib
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.remote import protocol as P
from dhcvt.acquisition.remote.client import parse_address
from dhcvt.acquisition.remote.faults import FaultRule
from dhcvt.hysteresis.errors import InvalidParameterError

finite = st.floats(allow_nan=False, allow_infinity=False)
u32 = st.integers(0, 2**32 - 1)


def test_header_layout_is_the_documented_16_bytes():
    """PROTOCOL.md: magic 'DHCV', version u8, type u8, flags u16, session u32, seq u32, big-endian."""
    data = P.encode_command(0x01020304, 0x0A0B0C0D, 1.5, -2.0)
    assert P.HEADER.size == 16
    assert data[:4] == b"DHCV"
    assert data[4] == P.PROTOCOL_VERSION == 1
    assert data[5] == P.MSG_COMMAND == 0x30
    assert data[8:12] == bytes([1, 2, 3, 4]) and data[12:16] == bytes([0x0A, 0x0B, 0x0C, 0x0D])
    assert len(data) == 32
    assert struct.unpack("!dd", data[16:]) == (1.5, -2.0)


@settings(max_examples=60, deadline=None)
@given(session=u32, seq=u32, motor=finite, drive=finite)
def test_command_round_trip(session, seq, motor, drive):
    h, body = P.decode(P.encode_command(session, seq, motor, drive))
    assert (h.msg_type, h.session, h.seq) == (P.MSG_COMMAND, session, seq)
    assert (body.motor_torque_Nm, body.drive_torque_Nm) == (motor, drive)


@settings(max_examples=60, deadline=None)
@given(seq=u32, t_s=finite, cseq=u32, counts=st.tuples(*[st.integers(0, 2**64 - 1)] * 3),
       truth=st.lists(finite, max_size=25))
def test_sample_round_trip_is_exact(seq, t_s, cseq, counts, truth):
    data = P.encode_sample(7, seq, t_s, cseq, P.STATE_RUNNING, P.FAULT_NONE, counts, truth)
    assert len(data) == 16 + 40 + 8 * len(truth)
    h, body = P.decode(data)
    assert h.seq == seq and body.t_s == t_s and body.command_seq == cseq
    assert (body.flywheel_counts, body.load_counts, body.motor_counts) == counts
    assert body.truth == tuple(truth)


def test_ack_hello_refuse_upload_round_trip():
    _, ack = P.decode(P.encode_ack(5, 9, P.MSG_START, P.STATE_RUNNING, P.FAULT_NONE, {"period": 12}))
    assert (ack.request_type, ack.state, ack.info) == (P.MSG_START, P.STATE_RUNNING, {"period": 12})
    _, hello_ack = P.decode(P.encode_hello_ack(5, P.MODE_REALTIME, 0.001, 100, {"identity": "x"}))
    assert (hello_ack.mode, hello_ack.control_period_s, hello_ack.watchdog_ms) == (P.MODE_REALTIME, 0.001, 100)
    _, refuse = P.decode(P.encode_refuse(5, "no"))
    assert (refuse.target_version, refuse.text) == (P.PROTOCOL_VERSION, "no")
    doc = b"{}" * 10
    digest = hashlib.sha256(doc).digest()
    _, up = P.decode(P.encode_upload(5, 3, P.DOC_FRICTION, len(doc), 0, digest, doc))
    assert (up.kind, up.total_bytes, up.offset, up.sha256, up.chunk) == (P.DOC_FRICTION, 20, 0, digest, doc)
    _, fault = P.decode(P.encode_fault(5, 3, P.STATE_FAULT, P.FAULT_WATCHDOG, "watchdog: quiet"))
    assert (fault.fault, fault.text) == (P.FAULT_WATCHDOG, "watchdog: quiet")


@pytest.mark.parametrize("data, message", [
    (b"DHCV\x01", "shorter than the 16-byte header"),
    (b"XXXX" + bytes(28), "magic b'XXXX'"),
    (P.encode_command(1, 2, 0.0, 0.0)[:-1], "COMMAND: datagram of 31 bytes; expected at least 32"),
    (P.encode_command(1, 2, 0.0, 0.0) + b"\0", "COMMAND: datagram of 33 bytes; its length fields say 32"),
    (P.encode_sample(1, 2, 0.0, 0, 0, 0, (0, 0, 0), (1.0, 2.0))[:-8], "SAMPLE: datagram of 64 bytes; its length fields say 72"),
    (P.HEADER.pack(P.MAGIC, 1, 0x7F, 0, 1, 1), "unknown message type 0x7f"),
    (P.HEADER.pack(P.MAGIC, 2, P.MSG_COMMAND, 0, 1, 1) + bytes(16), "COMMAND: protocol version 2; expected 1"),
    (P.encode_ack(1, 1, P.MSG_ARM, 0, 0, {})[:-2] + b"[]", "ACK: body is JSON list; expected an object"),
])
def test_malformed_datagrams_are_refused_with_the_defect(data, message):
    with pytest.raises(P.ProtocolError, match=message.replace("(", r"\(").replace("[", r"\[")):
        P.decode(data)
    assert issubclass(P.ProtocolError, RigError)


def test_encoders_refuse_oversized_parts():
    with pytest.raises(P.ProtocolError, match="exceeds UPLOAD_CHUNK_BYTES=32768"):
        P.encode_upload(1, 1, P.DOC_COMPENSATOR, 40000, 0, bytes(32), bytes(40000))
    with pytest.raises(P.ProtocolError, match="message type 0x30 is not a request"):
        P.encode_request(P.MSG_COMMAND, 1, 1)


@pytest.mark.parametrize("text, expected", [("127.0.0.1:5555", ("127.0.0.1", 5555)),
                                            (("localhost", 1), ("localhost", 1)),
                                            ("[::1]:80", ("::1", 80))])
def test_parse_address(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text, message", [("127.0.0.1", "expected HOST:PORT"), ("h:x", "port 'x' is not an integer"),
                                           ("h:0", "port in 1..65535"), (":80", "port in 1..65535")])
def test_parse_address_errors_name_the_address(text, message):
    with pytest.raises(InvalidParameterError, match=message):
        parse_address(text)


def test_fault_rule_pattern_is_by_index():
    rule = FaultRule(start_after=2, drop_every=3, duplicate_every=4, drop_burst=(10, 2))
    actions = [rule.action(i) for i in range(16)]
    # counted after start_after: i-2 = 0..13; drop when (i-2+1)%3==0, duplicate when %4==0, burst at 10, 11
    assert actions == ["pass", "pass", "pass", "pass", "drop", "duplicate", "pass", "drop", "pass", "duplicate",
                       "drop", "pass", "drop", "drop", "pass", "pass"]
    assert FaultRule.from_dict(rule.to_dict()) == rule
    with pytest.raises(ValueError, match="FaultRule.delay_s must be in"):
        FaultRule(delay_s=-1.0)
