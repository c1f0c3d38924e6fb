"""The hardware path on loopback: RemoteRig against SimTargetServer / `dhcvt serve-sim` (127.0.0.1 only).

Every server runs in a thread or a subprocess that the test always stops; every wait is bounded.
"""

from __future__ import annotations

import hashlib
import os
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from dhcvt.acquisition.backends import make_rig
from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.plans import make_plan
from dhcvt.acquisition.remote import RemoteRig
from dhcvt.acquisition.remote import protocol as P
from dhcvt.acquisition.remote.server import SimTargetServer
from dhcvt.acquisition.rig import RigCommand
from dhcvt.acquisition.rig_params import RigParams, load_rig_params
from dhcvt.acquisition.run_loop import run_plan
from dhcvt.acquisition.sim.testing import HostPaced
from dhcvt.cli import main
from dhcvt.datasets.dataset import read_dataset

#: A spin-down with one speed, cut short (2413 control periods on as-built, seed 3).
SPIN_DOWN_SHORT = {"speeds_rad_per_s": "10", "init_time_s": "0.2", "ratio_settle_s": "0.1",
                   "coast_timeout_s": "1.0", "rest_s": "0.1", "spin_up_timeout_s": "2"}
SEED = 3
#: Lock-step tests: a generous server watchdog so a loaded CI machine never trips it.
LOCKSTEP_WATCHDOG_S = 5.0


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The short spin-down in process on SimRig (the dataset every lock-step run must reproduce)."""
    path = tmp_path_factory.mktemp("inproc") / "ds"
    rig = HostPaced(make_rig("sim", seed=SEED))
    try:
        result = run_plan(rig, make_plan("spin-down", **SPIN_DOWN_SHORT), path, progress=False)
    finally:
        rig.close()
    assert result.status == "complete"
    return path


@pytest.fixture
def lockstep_server():
    server = SimTargetServer(seed=SEED, watchdog_s=LOCKSTEP_WATCHDOG_S).start()
    try:
        yield server
    finally:
        server.stop()


def test_lockstep_plan_gives_the_in_process_dataset(reference, lockstep_server, tmp_path):
    rig = RemoteRig(lockstep_server.address_text)
    try:
        assert isinstance(rig.parameters, RigParams)
        assert rig.parameters == load_rig_params("as-built")  # the parameters travelled in the handshake
        assert rig.mode == "lock-step"
        result = run_plan(rig, make_plan("spin-down", **SPIN_DOWN_SHORT), tmp_path / "remote", progress=False)
        stats = dict(rig.link_stats)
    finally:
        rig.close()
    assert result.status == "complete"
    ref, got = read_dataset(reference), read_dataset(tmp_path / "remote")
    # byte-identical samples: counters, commands, truth and t_s (lock-step is deterministic)
    assert (tmp_path / "remote" / "data.csv").read_bytes() == (reference / "data.csv").read_bytes()
    assert len(got.data) == len(ref.data) == result.n_rows
    assert got.meta["rig"]["backend"] == "remote" and ref.meta["rig"]["backend"] == "sim"
    assert got.rig_parameters == ref.rig_parameters
    assert stats["samples_received"] == result.n_rows
    assert stats["dropped_samples"] == stats["duplicate_samples"] == stats["late_samples"] == 0


def test_acquire_cli_over_remote_backend(reference, lockstep_server, tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["acquire", "spin-down", "--backend", "remote", "--address", lockstep_server.address_text,
            "--out", str(out), "--quiet"]
    for key, value in SPIN_DOWN_SHORT.items():
        args += ["--option", f"{key}={value}"]
    assert main(args) == 0
    assert "complete, 2413 rows" in capsys.readouterr().out
    assert (out / "data.csv").read_bytes() == (reference / "data.csv").read_bytes()


def test_remote_backend_needs_an_address(tmp_path, capsys):
    code = main(["acquire", "spin-down", "--backend", "remote", "--out", str(tmp_path / "r")])
    assert code == 1
    assert "needs the target's address: give --address HOST:PORT" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_no_target_is_a_clear_error():
    # a port nobody listens on: bind one and close it again
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        address = f"127.0.0.1:{s.getsockname()[1]}"
    with pytest.raises(RigError, match="(no target listening at 127.0.0.1:[0-9]+ .port unreachable|no handshake answer)"):
        RemoteRig(address, connect_timeout_s=0.5)


def test_wrong_protocol_version_is_refused_naming_both_versions(lockstep_server):
    with pytest.raises(RigError) as info:
        RemoteRig(lockstep_server.address_text, protocol_version=2)
    text = str(info.value)
    assert "refused" in text
    assert "client speaks version 2, this target speaks version 1" in text
    assert lockstep_server.status()["stats"]["refused"] == 1


def test_client_refuses_a_target_of_another_version():
    """A target answering HELLO with a version-2 HELLO_ACK is refused by the client."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    stop = threading.Event()

    def fake_target() -> None:
        while not stop.is_set():
            if not select.select([sock], [], [], 0.05)[0]:
                continue
            data, addr = sock.recvfrom(65535)
            h = P.decode_header(data)
            sock.sendto(P.encode_hello_ack(h.session, P.MODE_LOCKSTEP, 0.001, 100, {}, version=2), addr)

    thread = threading.Thread(target=fake_target, daemon=True)
    thread.start()
    try:
        with pytest.raises(RigError, match="speaks protocol version 2; this client speaks version 1"):
            RemoteRig(f"127.0.0.1:{sock.getsockname()[1]}", connect_timeout_s=2.0)
    finally:
        stop.set()
        thread.join(5.0)
        sock.close()


def test_upload_documents_acknowledged_by_sha256(lockstep_server, rng, tmp_path):
    compensator = bytes(rng.integers(32, 127, size=70_000, dtype="uint8"))  # three chunks
    friction_path = tmp_path / "friction.json"
    friction_path.write_text('{"input_friction": {"coulomb_Nm": 0.01}}', encoding="utf-8")
    with RemoteRig(lockstep_server.address_text) as rig:
        assert rig.upload_document("compensator", compensator) == hashlib.sha256(compensator).hexdigest()
        assert rig.upload_file("friction", friction_path) == hashlib.sha256(friction_path.read_bytes()).hexdigest()
        status = rig.status()
        with pytest.raises(ValueError, match="kind 'model'; expected one of \\['compensator', 'friction'\\]"):
            rig.upload_document("model", b"{}")
    assert lockstep_server.documents["compensator"][0] == compensator
    assert lockstep_server.documents["friction"][0] == friction_path.read_bytes()
    assert status["documents"] == {"compensator": hashlib.sha256(compensator).hexdigest(),
                                   "friction": hashlib.sha256(friction_path.read_bytes()).hexdigest()}


def _wait_for_state(server: SimTargetServer, state: str, timeout_s: float = 3.0) -> dict:
    deadline = time.monotonic() + timeout_s
    status = server.status()
    while status["state"] != state and time.monotonic() < deadline:
        time.sleep(0.01)
        status = server.status()
    return status


def test_lockstep_watchdog_puts_target_in_safe_state_and_client_raises():
    server = SimTargetServer(seed=SEED).start()  # default watchdog 100 ms
    try:
        assert server.watchdog_s == 0.1
        rig = RemoteRig(server.address_text)
        try:
            rig.read()
            for _ in range(5):
                rig.write(RigCommand(motor_torque_Nm=0.0, drive_torque_Nm=1.0))
                rig.advance()
            assert server.status()["held_command"]["drive_torque_Nm"] == 1.0
            status = _wait_for_state(server, "fault")  # the client is silent now
            assert status["state"] == "fault" and status["fault"] == "watchdog"
            assert "watchdog: no command for" in status["fault_text"] and "(limit 100 ms)" in status["fault_text"]
            assert status["held_command"] == {"motor_torque_Nm": 0.0, "drive_torque_Nm": 0.0}
            with pytest.raises(RigError, match="watchdog fault .*watchdog: no command for"):
                rig.advance()
        finally:
            rig.close()
    finally:
        server.stop()


def test_realtime_watchdog_removes_the_drive_torque():
    server = SimTargetServer(seed=SEED, realtime=True).start()
    try:
        rig = RemoteRig(server.address_text)
        try:
            assert rig.mode == "real-time"
            rig.read()
            for _ in range(30):
                rig.write(RigCommand(motor_torque_Nm=0.0, drive_torque_Nm=0.5))
                rig.advance()
            driven = rig.read().truth["drive_torque_applied_Nm"]
            status = _wait_for_state(server, "fault")
            time.sleep(0.02)  # a few more ticks in the safe state
            applied = server.rig.read().truth["drive_torque_applied_Nm"]
        finally:
            rig.close()
    finally:
        server.stop()
    assert driven > 0.0
    assert status["fault"] == "watchdog"
    assert applied == 0.0


def test_realtime_samples_follow_the_target_clock():
    """Real time: every sample is the newest tick; periods only increase, on the 1 kHz grid of t_s;
    the periods the client skipped (it was slower than the target) are counted, none dropped.

    (A full plan through run_plan in real time is not asserted here: on a loaded shared machine a
    client that misses more than 2.5 periods trips the run loop's own "sample missing" interlock,
    which is the right outcome on hardware too.)
    """
    server = SimTargetServer(seed=SEED, realtime=True, watchdog_s=1.0).start()
    try:
        with RemoteRig(server.address_text, timeout_s=1.0) as rig:
            periods, times = [], []
            for _ in range(200):
                sample = rig.read()
                periods.append(round(sample.t_s / rig.control_period_s))
                times.append(sample.t_s)
                rig.write(RigCommand())
                rig.advance()
            stats = dict(rig.link_stats)
    finally:
        server.stop()
    assert all(b > a for a, b in zip(periods, periods[1:]))
    assert all(abs(t - k * 0.001) < 1e-9 for t, k in zip(times, periods))
    # skipped = sum of the jumps beyond one period between consecutive consumed samples (+ the last advance)
    assert stats["skipped_samples"] >= sum(b - a - 1 for a, b in zip(periods, periods[1:]))
    assert stats["dropped_samples"] == 0 and stats["late_samples"] == 0
    assert stats["samples_received"] >= 200


def test_a_second_client_supersedes_the_first(lockstep_server):
    first = RemoteRig(lockstep_server.address_text)
    try:
        first.read()
        with RemoteRig(lockstep_server.address_text) as second:
            second.read()
            with pytest.raises(RigError, match="not the target's open session"):
                first.advance()
    finally:
        first.close()


def _start_serve_sim(*extra: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "dhcvt", "serve-sim", "--port", "0", "--seed", str(SEED), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    deadline = time.monotonic() + 60.0
    line = ""
    while time.monotonic() < deadline and proc.poll() is None:
        if select.select([proc.stdout], [], [], 0.5)[0]:
            line = proc.stdout.readline()
            break
    if "listening on " not in line:
        proc.kill()
        proc.wait(10)
        raise AssertionError(f"serve-sim did not start: {line!r} {proc.stderr.read()!r}")
    return proc, line.split("listening on ", 1)[1].split()[0]


def test_killing_serve_sim_mid_run_leaves_an_aborted_readable_dataset(tmp_path):
    proc, address = _start_serve_sim("--as-fast-as-asked", "--watchdog-ms", "5000")
    try:
        rig = RemoteRig(address, timeout_s=0.5)
        killed = threading.Event()

        def killer() -> None:
            deadline = time.monotonic() + 30.0
            while rig.link_stats["samples_received"] < 300 and time.monotonic() < deadline:
                time.sleep(0.005)
            proc.kill()
            killed.set()

        thread = threading.Thread(target=killer, daemon=True)
        thread.start()
        try:
            with pytest.raises(RigError, match="(connection to target .* lost|no sample from target)"):
                run_plan(rig, make_plan("spin-down", **SPIN_DOWN_SHORT), tmp_path / "killed", progress=False)
        finally:
            thread.join(35.0)
            rig.close()
        assert killed.is_set()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        proc.stdout.close()
        proc.stderr.close()
    ds = read_dataset(tmp_path / "killed", allow_incomplete=True)
    assert ds.status == "aborted"
    assert ds.reason.startswith("error: RigError: RemoteRig:")
    assert 300 <= len(ds.data) < 2413


def test_sigterm_stops_serve_sim_cleanly():
    proc, address = _start_serve_sim("--realtime")
    try:
        with RemoteRig(address, timeout_s=1.0) as rig:
            assert rig.mode == "real-time" and rig.describe()["seed"] == SEED
            rig.read()
        proc.terminate()
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
    assert proc.returncode == 0
    assert "stopped after 1 session(s)" in err


def test_two_plans_on_one_remote_rig_continue_like_simrig(tmp_path):
    """STOP after a plan and START for the next keep the rig where it is, as SimRig in process does."""
    def two_plans(rig, where):
        first = run_plan(rig, make_plan("ratio-test"), where / "a", progress=False, max_duration_s=0.4)
        second = run_plan(rig, make_plan("spin-down", **SPIN_DOWN_SHORT), where / "b", progress=False,
                          max_duration_s=0.4)
        return first, second

    sim = HostPaced(make_rig("sim", seed=SEED))
    try:
        two_plans(sim, tmp_path / "sim")
    finally:
        sim.close()
    server = SimTargetServer(seed=SEED, watchdog_s=LOCKSTEP_WATCHDOG_S).start()
    try:
        with RemoteRig(server.address_text) as rig:
            results = two_plans(rig, tmp_path / "remote")
    finally:
        server.stop()
    assert [r.status for r in results] == ["complete", "complete"]
    for name in ("a", "b"):
        assert (tmp_path / "remote" / name / "data.csv").read_bytes() == (tmp_path / "sim" / name / "data.csv").read_bytes()
    assert read_dataset(tmp_path / "remote" / "b").data["t_s"].iloc[0] == pytest.approx(0.4)


@pytest.mark.hardware
def test_hardware_target_handshake_and_one_sample():
    """Against a real target (DHCVT_RIG_ADDRESS=HOST:PORT): parameters arrive, one safe period runs."""
    with RemoteRig(os.environ["DHCVT_RIG_ADDRESS"]) as rig:
        assert isinstance(rig.parameters, RigParams)
        first = rig.read()
        rig.write(RigCommand())
        rig.advance()
        assert rig.read().t_s > first.t_s


def test_serve_sim_help_lists_modes(capsys):
    with pytest.raises(SystemExit):
        main(["serve-sim", "--help"])
    out = capsys.readouterr().out
    assert "--as-fast-as-asked" in out and "--realtime" in out and "--watchdog-ms" in out


def test_reference_path_exists(reference):
    assert Path(reference, "meta.json").is_file()
