"""Optional HMAC-SHA256 authentication of the datagrams (PROTOCOL.md "Authentication").

Stage 1: the C target's own SHA-256 and HMAC-SHA256 equal hashlib/hmac on the published
vectors (FIPS 180-2 appendix B: "abc", the 448-bit message, one million 'a'; RFC 4231 test cases
1-7, whose expected tags are written here as published). Stage 2: with a key, a run completes
against ``serve-sim``'s server (the toy target) and the C target while a forged datagram (the
live session from the host's own port, wrong tag) and a replayed one are dropped and counted;
a host with the wrong key, or none, cannot start a session.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import subprocess

import numpy as np
import pytest
from c_reference_target import C_DIR, CC, Launcher

from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.remote import auth
from dhcvt.acquisition.remote import protocol as P
from dhcvt.acquisition.remote.client import RemoteTarget, stream_setpoints
from dhcvt.acquisition.target.executor import TargetDocuments

KEY = bytes.fromhex("8f3a" * 16)
OTHER_KEY = bytes.fromhex("11" * 32)

# RFC 4231 section 4: (key, data, HMAC-SHA-256) as published (test case 5 is truncated to 128 bits there).
RFC4231 = [
    (b"\x0b" * 20, b"Hi There", "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"),
    (b"Jefe", b"what do ya want for nothing?", "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"),
    (b"\xaa" * 20, b"\xdd" * 50, "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe"),
    (bytes(range(1, 26)), b"\xcd" * 50, "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b"),
    (b"\x0c" * 20, b"Test With Truncation", "a3b6167473100ee06e0c796c2955552b"),
    (b"\xaa" * 131, b"Test Using Larger Than Block-Size Key - Hash Key First",
     "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54"),
    (b"\xaa" * 131, b"This is a test using a larger than block-size key and a larger than block-size data. The "
                    b"key needs to be hashed before being used by the HMAC algorithm.",
     "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2"),
]
# FIPS 180-2 appendix B (SHA-256).
FIPS180 = [
    (b"abc", "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"),
    (b"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq",
     "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"),
    (b"a" * 1_000_000, "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0"),
]


@pytest.fixture(scope="module")
def auth_tool(tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler on this system")
    out = tmp_path_factory.mktemp("auth_tool") / "tool_auth_check"
    res = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2",
                          *(str(C_DIR / s) for s in ("tool_auth_check.c", "dhcvt_auth.c", "dhcvt_wire.c")),
                          "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return out


@pytest.mark.parametrize(("message", "digest"), FIPS180, ids=["abc", "448-bit", "million-a"])
def test_c_sha256_on_the_fips_180_2_vectors(auth_tool, tmp_path, message, digest):
    f = tmp_path / "m"
    f.write_bytes(message)
    got = subprocess.run([str(auth_tool), "sha256", str(f)], capture_output=True, text=True, timeout=30).stdout
    assert hashlib.sha256(message).hexdigest() == digest  # stage 1: the reference reproduces the publication
    assert got.strip() == digest


@pytest.mark.parametrize(("key", "message", "expected"), RFC4231, ids=[f"case-{i}" for i in range(1, 8)])
def test_c_hmac_sha256_on_the_rfc_4231_vectors(auth_tool, tmp_path, key, message, expected):
    f = tmp_path / "m"
    f.write_bytes(message)
    got = subprocess.run([str(auth_tool), "hmac", key.hex(), str(f)], capture_output=True, text=True,
                         timeout=30).stdout.strip()
    reference = hmac.new(key, message, hashlib.sha256).hexdigest()
    assert reference.startswith(expected) and got.startswith(expected)
    assert got == reference


def test_replay_window_accepts_each_counter_once_within_64(rng):
    window = auth.ReplayWindow()
    counters = 10_000 + np.arange(300)
    shuffled = counters.copy()
    for i in range(0, 300, 20):  # reordered within blocks of 20 (< the 64 of the window)
        rng.shuffle(shuffled[i:i + 20])
    assert all(window.accept(int(c)) for c in shuffled)
    assert not any(window.accept(int(c)) for c in counters[-64:])  # every one a replay now
    assert not window.accept(int(counters[0]))  # older than the window
    assert window.accept(int(counters[-1]) + 100)


def test_sealed_datagram_round_trip_and_tamper():
    data = P.encode_request(P.MSG_STATUS, 77, 5)
    sealed = auth.Sealer(KEY, auth.HOST_TO_TARGET, start=42).seal(data)
    assert auth.open_datagram(sealed, KEY, auth.HOST_TO_TARGET) == (data, 42)
    for bad, reason in ((sealed[:-1] + bytes([sealed[-1] ^ 1]), "bad_tag"), (data, "unauthenticated")):
        with pytest.raises(auth.AuthError) as info:
            auth.open_datagram(bad, KEY, auth.HOST_TO_TARGET)
        assert info.value.reason == reason
    with pytest.raises(auth.AuthError):  # reflected back to its sender: the direction differs
        auth.open_datagram(sealed, KEY, auth.TARGET_TO_HOST)
    with pytest.raises(auth.AuthError):
        auth.open_datagram(sealed, OTHER_KEY, auth.HOST_TO_TARGET)


def test_key_file_errors_name_the_file(tmp_path):
    good = tmp_path / "rig.key"
    good.write_text("# the rig's key\n" + KEY.hex()[:32] + "\n  " + KEY.hex()[32:] + "\n")
    assert auth.load_key(good) == KEY
    for text, match in (("abcd", "key of 2 bytes; expected at least 16"), ("zz" * 20, "hexadecimal digits only")):
        bad = tmp_path / "bad.key"
        bad.write_text(text)
        with pytest.raises(RigError, match=f"--key-file {bad}: .*{match}"):
            auth.load_key(bad)
    with pytest.raises(RigError, match="cannot read the key file"):
        auth.load_key(tmp_path / "missing.key")


def test_listening_beyond_loopback_without_a_key_warns():
    assert auth.warn_if_exposed("127.0.0.1", None) is None
    assert auth.warn_if_exposed("0.0.0.0", KEY) is None
    assert "without a key" in auth.warn_if_exposed("0.0.0.0", None)


@pytest.fixture
def keyed(tmp_path_factory):
    launcher = Launcher(tmp_path_factory)
    yield lambda kind, key: launcher(kind, key=key)
    launcher.close()


@pytest.mark.parametrize("kind", ["python", "c"])
def test_forged_and_replayed_datagrams_are_dropped_and_counted(keyed, kind):
    address, sp, control = keyed(kind, KEY)
    with RemoteTarget(address, key=KEY) as target:
        if control is not None:  # the C target runs what the host packs and uploads
            target.configure(TargetDocuments(control=json.loads(control)))
        else:
            target.start()
        live = target._session
        done = {"rows": 0, "sent": False}

        def on_samples(rows: np.ndarray) -> None:
            done["rows"] += len(rows)
            if done["sent"] or done["rows"] < 300:
                return
            done["sent"] = True
            # forged: the live session, from the host's own port, a block that would conflict - wrong tag
            forged = auth.Sealer(OTHER_KEY, auth.HOST_TO_TARGET).seal(
                P.encode_setpoints(live, 1, first_period=done["rows"] + 50, telemetry_ack=0, rows=sp[:10]))
            target._sock.send(forged)
            # replayed: a genuine datagram (a heartbeat) sent twice
            genuine = target._sealer.seal(P.encode_setpoints(live, 2, first_period=0, telemetry_ack=0,
                                                             rows=sp[:0]))
            target._sock.send(genuine)
            target._sock.send(genuine)

        samples = stream_setpoints(target, sp, on_samples=on_samples)
        st = target.status()
    assert len(samples) == len(sp) and done["sent"]  # the run completed, every sample
    assert st["state"] == "done"
    assert st["stats"]["auth_failed"] == 1 and st["stats"]["replayed"] == 1


@pytest.mark.parametrize("kind", ["python", "c"])
def test_a_host_with_the_wrong_key_or_none_cannot_start_a_session(keyed, kind):
    address, _, _ = keyed(kind, KEY)
    with pytest.raises(RigError, match="authentication failed: the HELLO's tag does not verify"):
        RemoteTarget(address, key=OTHER_KEY, connect_timeout_s=0.5)
    with pytest.raises(RigError, match="authentication required"):
        RemoteTarget(address, connect_timeout_s=0.5)
    with RemoteTarget(address, key=KEY) as target:  # the right key still works
        assert target.status()["stats"]["auth_failed"] >= 2


@pytest.mark.parametrize("kind", ["python", "c"])
def test_a_keyed_host_against_a_target_without_a_key(keyed, kind):
    address, _, _ = keyed(kind, None)
    with pytest.raises(RigError, match="this target has no key"):
        RemoteTarget(address, key=KEY, connect_timeout_s=0.5)
