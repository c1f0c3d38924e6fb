"""Protocol version 2 byte layout (acquisition/remote/PROTOCOL.md): round trips and malformed datagrams."""

from __future__ import annotations

import hashlib
import struct

import numpy as np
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
SP = np.dtype([("period", "<i8"), ("ref_rad", "<f8"), ("mode", "<i4"), ("gain", "<f4"), ("flag", "u1")])


def test_header_layout_is_the_documented_16_bytes():
    """PROTOCOL.md: magic 'DHCV', version u8 = 2, type u8, flags u16, session u32, seq u32, big-endian."""
    rows = np.zeros(2, SP)
    data = P.encode_setpoints(0x01020304, 0x0A0B0C0D, first_period=5, telemetry_ack=3, rows=rows, end_of_stream=True)
    assert P.HEADER.size == 16
    assert data[:4] == b"DHCV"
    assert data[4] == P.PROTOCOL_VERSION == 2
    assert data[5] == P.MSG_SETPOINTS == 0x40
    assert data[6:8] == bytes([0, P.FLAG_END_OF_STREAM])
    assert data[8:12] == bytes([1, 2, 3, 4]) and data[12:16] == bytes([0x0A, 0x0B, 0x0C, 0x0D])
    # body: first period Q, rows H, row bytes H, telemetry ack Q, then rows in the dtype's own layout
    assert struct.unpack("!QHHQ", data[16:36]) == (5, 2, SP.itemsize, 3)
    assert len(data) == 36 + 2 * SP.itemsize == 36 + 2 * 25


@settings(max_examples=40, deadline=None)
@given(first=st.integers(0, 2**62), ack=st.integers(0, 2**62),
       values=st.lists(st.tuples(finite, st.integers(-2**31, 2**31 - 1), st.integers(0, 255)), max_size=40))
def test_setpoint_block_round_trip_is_exact(first, ack, values):
    rows = np.zeros(len(values), SP)
    for i, (ref, mode, flag) in enumerate(values):
        rows[i] = (first + i, ref, mode, np.float32(ref) if abs(ref) < 1e38 else 0.0, flag)
    h, block = P.decode(P.encode_setpoints(7, 9, first_period=first, telemetry_ack=ack, rows=rows), setpoint_dtype=SP)
    assert (h.msg_type, h.seq, block.first_period, block.telemetry_ack, block.end_of_stream) == (
        P.MSG_SETPOINTS, 9, first, ack, False)
    assert block.rows.tobytes() == rows.tobytes()


def test_telemetry_round_trip_carries_the_buffer_status():
    sm = np.dtype([("enc", "<u2"), ("u", "<f8")])
    rows = np.array([(65535, 1.5), (0, -2.0)], sm)
    data = P.encode_telemetry(3, 4, first_period=100, rows=rows, state=P.STATE_RUNNING, fault=P.FAULT_NONE,
                              setpoints_through=600, next_period=102, setpoint_fill=498, telemetry_fill=12,
                              underrun_periods=0, late_blocks=1, status_flags=P.STATUS_CLOCK_RUNNING)
    _, tb = P.decode(data, sample_dtype=sm)
    assert (tb.first_period, tb.setpoints_through, tb.next_period, tb.setpoint_fill, tb.telemetry_fill,
            tb.late_blocks, tb.status_flags) == (100, 600, 102, 498, 12, 1, P.STATUS_CLOCK_RUNNING)
    assert tb.rows.tolist() == [(65535, 1.5), (0, -2.0)]


def test_dtype_description_round_trip_and_refusals():
    wire = P.dtype_to_wire(SP)
    assert wire[0] == ["period", "<i8"] and wire[-1] == ["flag", "|u1"]
    assert P.dtype_from_wire(wire) == SP
    assert P.dtype_from_wire(P.dtype_to_wire(np.dtype([("x", ">f8")]))) == np.dtype([("x", "<f8")])
    with pytest.raises(P.ProtocolError, match="expected a structured dtype"):
        P.dtype_to_wire(np.dtype("<f8"))
    with pytest.raises(P.ProtocolError, match="field 'name' has type <U4"):
        P.dtype_to_wire(np.dtype([("name", "<U4")]))
    with pytest.raises(P.ProtocolError, match="expected a little-endian integer or float"):
        P.dtype_from_wire([["x", ">f8"]])
    with pytest.raises(P.ProtocolError, match="expected a non-empty list"):
        P.dtype_from_wire([])


def test_ack_hello_refuse_upload_fault_reject_round_trip():
    _, ack = P.decode(P.encode_ack(5, 9, P.MSG_START, P.STATE_RUNNING, P.FAULT_NONE, {"period": 12}))
    assert (ack.request_type, ack.state, ack.info) == (P.MSG_START, P.STATE_RUNNING, {"period": 12})
    _, hello_ack = P.decode(P.encode_hello_ack(5, P.MODE_REALTIME, 0.001, 100, {"identity": "x"}))
    assert (hello_ack.mode, hello_ack.control_period_s, hello_ack.watchdog_ms) == (P.MODE_REALTIME, 0.001, 100)
    _, refuse = P.decode(P.encode_refuse(5, "no"))
    assert (refuse.target_version, refuse.text) == (P.PROTOCOL_VERSION, "no")
    doc = b"{}" * 10
    digest = hashlib.sha256(doc).digest()
    _, up = P.decode(P.encode_upload(5, 3, P.DOC_CONTROL, len(doc), 0, digest, doc))
    assert (up.kind, up.total_bytes, up.offset, up.sha256, up.chunk) == (P.DOC_CONTROL, 20, 0, digest, doc)
    _, fault = P.decode(P.encode_fault(5, 3, P.STATE_FAULT, P.FAULT_UNDERRUN, 2**40, "underrun: dry"))
    assert (fault.fault, fault.period, fault.text) == (P.FAULT_UNDERRUN, 2**40, "underrun: dry")
    _, rej = P.decode(P.encode_reject(5, 4, 70, 20, P.REJECT_LATE, 95, "late: x"))
    assert (rej.first_period, rej.n_rows, rej.reason, rej.next_period, rej.text) == (70, 20, P.REJECT_LATE, 95,
                                                                                     "late: x")


_GOOD_SP = P.encode_setpoints(1, 2, first_period=0, telemetry_ack=0, rows=np.zeros(2, SP))


@pytest.mark.parametrize("data, message", [
    (b"DHCV\x02", "shorter than the 16-byte header"),
    (b"XXXX" + bytes(28), "magic b'XXXX'"),
    (_GOOD_SP[:-1], "SETPOINTS: datagram of 85 bytes; its length fields say 86"),
    (_GOOD_SP[:30], "SETPOINTS: datagram of 30 bytes; expected at least 36"),
    (P.HEADER.pack(P.MAGIC, 2, 0x7F, 0, 1, 1), "unknown message type 0x7f"),
    (P.HEADER.pack(P.MAGIC, 1, P.MSG_SETPOINTS, 0, 1, 1) + bytes(20), "SETPOINTS: protocol version 1; expected 2"),
    (P.encode_ack(1, 1, P.MSG_ARM, 0, 0, {})[:-2] + b"[]", "ACK: body is JSON list; expected an object"),
])
def test_malformed_datagrams_are_refused_with_the_defect(data, message):
    with pytest.raises(P.ProtocolError, match=message.replace("(", r"\(").replace("[", r"\[")):
        P.decode(data, setpoint_dtype=SP)
    assert issubclass(P.ProtocolError, RigError)


def test_rows_of_another_width_are_refused():
    other = np.dtype([("period", "<i8")])
    data = P.encode_setpoints(1, 2, first_period=0, telemetry_ack=0, rows=np.zeros(3, other))
    with pytest.raises(P.ProtocolError, match="rows of 8 bytes; the agreed dtype has 25"):
        P.decode(data, setpoint_dtype=SP)
    with pytest.raises(P.ProtocolError, match="no block dtype agreed"):
        P.decode(data)


def test_encoders_refuse_oversized_parts():
    with pytest.raises(P.ProtocolError, match="exceeds UPLOAD_CHUNK_BYTES=32768"):
        P.encode_upload(1, 1, P.DOC_COMPENSATOR, 40000, 0, bytes(32), bytes(40000))
    with pytest.raises(P.ProtocolError, match="message type 0x40 is not a request"):
        P.encode_request(P.MSG_SETPOINTS, 1, 1)
    with pytest.raises(P.ProtocolError, match="exceeds MAX_DATAGRAM_BYTES"):
        P.encode_setpoints(1, 1, first_period=0, telemetry_ack=0, rows=np.zeros(3000, SP))
    assert P.max_rows(SP, P.SETPOINTS_FIXED_BYTES) == (60000 - 16 - 20) // 25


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


def test_fault_rule_random_drops_are_seeded_and_near_their_rate():
    rule = FaultRule(drop_probability=0.05, seed=11)
    actions = [rule.action(i) for i in range(4000)]
    assert actions == [rule.action(i) for i in range(4000)]  # reproducible by index
    share = actions.count("drop") / len(actions)
    assert 0.035 < share < 0.065
    assert [FaultRule(drop_probability=0.05, seed=12).action(i) for i in range(4000)] != actions
    with pytest.raises(ValueError, match="drop_probability must be in"):
        FaultRule(drop_probability=1.0)
