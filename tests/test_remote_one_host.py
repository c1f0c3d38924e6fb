"""Only the session's host commands the target (PROTOCOL.md "One host at a time").

During a run a second client on loopback, from another port, sends HELLO (another session id),
SETPOINTS with the live session's id and BYE with it: the run completes with every sample, each
datagram is refused and counted (``busy``, ``foreign_address``). After BYE the target serves the
other host; with ``--allow-takeover`` a HELLO from another host replaces the session. The same
rules hold in ``serve-sim``'s server (Python, the toy target) and in the C reference target.
"""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest
from c_reference_target import Launcher

from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.remote import protocol as P
from dhcvt.acquisition.remote.client import RemoteTarget, stream_setpoints
from dhcvt.acquisition.target.executor import TargetDocuments


@pytest.fixture
def launch(tmp_path_factory):
    launcher = Launcher(tmp_path_factory)
    yield launcher
    launcher.close()


class Intruder:
    """A second client on loopback (its own port) that sends raw datagrams and reads the answers."""

    def __init__(self, address: str) -> None:
        host, port = address.split(":")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(1.0)
        self.to = (host, int(port))

    def send(self, data: bytes) -> tuple[P.Header, object]:
        self.sock.sendto(data, self.to)
        while True:
            reply, _ = self.sock.recvfrom(65535)
            h, body = P.decode(reply)
            if h.msg_type in (P.MSG_REFUSE, P.MSG_HELLO_ACK):
                return h, body

    def close(self) -> None:
        self.sock.close()


def _configure(target: RemoteTarget, control: str | None) -> None:
    if control is not None:  # the C target runs what the host packs and uploads
        target.configure(TargetDocuments(control=json.loads(control)))
    else:
        target.start()


@pytest.mark.parametrize("kind", ["python", "c"])
def test_a_second_host_is_refused_and_counted_while_the_run_completes(launch, kind):
    address, sp, control = launch(kind)
    intruder = Intruder(address)
    answers: list[str] = []
    try:
        with RemoteTarget(address) as target:
            _configure(target, control)
            live = target._session
            sent = {"done": False, "rows": 0}

            def on_samples(rows: np.ndarray) -> None:
                sent["rows"] += len(rows)
                if sent["done"] or sent["rows"] < 300:
                    return
                sent["done"] = True
                for data in (P.encode_hello(live ^ 0x5A5A5A5A, {"client": "intruder"}),
                             P.encode_setpoints(live, 1, first_period=sent["rows"] + 600,
                                                telemetry_ack=0, rows=sp[:10]),
                             P.encode_request(P.MSG_BYE, live, 99_999)):
                    h, body = intruder.send(data)
                    assert h.msg_type == P.MSG_REFUSE
                    answers.append(body.text)

            samples = stream_setpoints(target, sp, on_samples=on_samples)
            st = target.status()
        assert len(samples) == len(sp) and sent["done"]  # the run completed unchanged, every sample
        assert st["state"] == "done"
        assert answers[0].startswith("busy: the target serves a session of host 127.0.0.1:")
        assert all("not the target's open session" in a for a in answers[1:])
        assert st["stats"]["busy"] == 1 and st["stats"]["foreign_address"] == 2
        # the session ended with BYE: now the other host may open one
        h, _ = intruder.send(P.encode_hello(0x1234567, {"client": "next host"}))
        assert h.msg_type == P.MSG_HELLO_ACK
    finally:
        intruder.close()


@pytest.mark.parametrize("kind", ["python", "c"])
def test_takeover_only_when_allowed(launch, kind):
    address, _, _ = launch(kind, allow_takeover=True)
    intruder = Intruder(address)
    try:
        target = RemoteTarget(address)
        h, _ = intruder.send(P.encode_hello(target._session ^ 1, {"client": "takes over"}))
        assert h.msg_type == P.MSG_HELLO_ACK  # the newcomer owns the rig
        with pytest.raises(RigError, match="not the target's open session"):
            target.status()
        target._closed = True
        target._sock.close()
    finally:
        intruder.close()


def test_a_silent_host_frees_the_target_after_the_watchdog(launch):
    """Not running and the host silent for longer than the look-ahead plus the watchdog: the
    session is over (the rig is safe), another host may connect without takeover."""
    address, _, _ = launch("python")
    first = RemoteTarget(address)
    intruder = Intruder(address)
    try:
        h, _ = intruder.send(P.encode_hello(first._session ^ 1, {"client": "too early"}))
        assert h.msg_type == P.MSG_REFUSE
        time.sleep(0.7)  # look-ahead 0.5 s + watchdog 0.1 s
        h, _ = intruder.send(P.encode_hello(first._session ^ 1, {"client": "after the watchdog"}))
        assert h.msg_type == P.MSG_HELLO_ACK
    finally:
        first._closed = True
        first._sock.close()
        intruder.close()
