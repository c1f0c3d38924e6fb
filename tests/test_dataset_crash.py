"""Crash safety with real processes: SIGKILL at random points, SIGTERM and SIGINT.

A child process runs the real run loop and writer on the fake rig's target (a 3600 s plan that never
finishes in the test) and prints the run time its plan has reached. After the kill:

* ``meta.json`` exists and says ``running`` (nothing closed it);
* ``read_dataset(..., allow_incomplete=True)`` returns contiguous rows ``t_s = k·1 ms``;
* every row older than the flush interval (0.25 s) plus one period before the last run time
  the child printed is on disk (the writer flushed it to the OS);
* ``recover_dataset`` marks it ``aborted`` and a plain ``read_dataset`` then succeeds.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dhcvt.datasets.dataset import DatasetError, read_dataset, read_meta, recover_dataset

TESTS_DIR = Path(__file__).resolve().parent

CHILD = r"""
import signal
import sys
# A child started from a non-interactive shell's background job inherits SIGINT ignored;
# the test needs Ctrl-C to arrive as it does in a terminal.
signal.signal(signal.SIGINT, signal.default_int_handler)
from dhcvt.acquisition.run_loop import run_plan
from test_runloop_fakes import ConstantPlan, FakeRig

def report(samples):
    # the first period of the block: every row before it has been handed to the writer
    sys.stdout.write(f"t={int(samples['period'][0]) * 0.001!r}\n")
    sys.stdout.flush()

out = sys.argv[1]
sys.stdout.write("ready\n"); sys.stdout.flush()
try:
    run_plan(FakeRig(), ConstantPlan(duration_s=3600.0, drive_torque_Nm=0.001, on_block=report), out,
             progress=False, flush_interval_s=0.25)
except KeyboardInterrupt:
    sys.exit(130)
"""


def _spawn(out: Path) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS_DIR), env.get("PYTHONPATH", "")])
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=str(out.parent),
    )


def _wait_until_running(proc: subprocess.Popen, out: Path, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not (out / "data.csv").exists():
        if proc.poll() is not None:
            raise AssertionError(f"child exited early: {proc.stderr.read().decode()}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError("child did not start writing within 30 s")
        time.sleep(0.01)


def _wait_until_rows_on_disk(proc: subprocess.Popen, out: Path, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while (out / "data.csv").read_bytes().count(b"\n") < 2:
        if proc.poll() is not None:
            raise AssertionError(f"child exited early: {proc.stderr.read().decode()}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"child wrote no data row within {timeout_s} s")
        time.sleep(0.01)


def _last_reported_t_s(stdout: bytes) -> float | None:
    times = [float(line[2:]) for line in stdout.decode().splitlines() if line.startswith("t=")]
    return times[-1] if times else None


@pytest.mark.slow
def test_sigkill_at_random_points_keeps_every_flushed_row(tmp_path, rng):
    delays_s = rng.uniform(0.0, 1.5, size=5)
    for i, delay_s in enumerate(delays_s):
        out = tmp_path / f"run{i}"
        proc = _spawn(out)
        _wait_until_running(proc, out)
        time.sleep(float(delay_s))
        proc.send_signal(signal.SIGKILL)
        stdout, _ = proc.communicate(timeout=30)
        assert proc.returncode == -signal.SIGKILL

        assert read_meta(out)["status"] == "running"
        with pytest.raises(DatasetError, match="'running'"):
            read_dataset(out)
        ds = read_dataset(out, allow_incomplete=True)
        n = len(ds.data)
        np.testing.assert_allclose(ds.data["t_s"].to_numpy(), np.arange(n) * 0.001, atol=1e-9)
        t_reported = _last_reported_t_s(stdout)
        if t_reported is not None:
            must_have = int(np.floor((t_reported - 0.25 - 0.001) / 0.001)) + 1
            assert n >= must_have, (delay_s, t_reported, n)

        meta = recover_dataset(out)
        assert meta["status"] == "aborted" and meta["n_rows"] == n
        assert "did not finish" in meta["reason"]
        recovered = read_dataset(out)
        assert recovered.status == "aborted" and len(recovered.data) == n


@pytest.mark.parametrize("sig, words", [(signal.SIGTERM, "signal SIGTERM"), (signal.SIGINT, "Ctrl-C")])
def test_sigterm_and_sigint_close_the_dataset_aborted(tmp_path, sig, words):
    out = tmp_path / "run"
    proc = _spawn(out)
    _wait_until_running(proc, out)
    _wait_until_rows_on_disk(proc, out)  # past open(): a signal during open() is its own test
    time.sleep(0.3)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr.decode()
    ds = read_dataset(out)  # closed properly: no recovery needed
    assert ds.status == "aborted"
    assert ds.reason.startswith("interrupted: ") and words in ds.reason
    assert len(ds.data) > 0


@pytest.mark.parametrize("sig, words", [(signal.SIGTERM, "signal SIGTERM"), (signal.SIGINT, "Ctrl-C")])
def test_a_signal_while_the_writer_opens_closes_the_dataset_aborted(tmp_path, sig, words):
    """A signal while the writer creates meta.json and data.csv is held until both exist, then
    leaves a readable 'aborted' dataset, not one that says 'running'. Writing the header is
    slowed here so that the signal surely arrives in the middle of open() (sent to the process,
    the OS may hand it to any of its threads)."""
    out = tmp_path / "run"
    child = CHILD.replace(
        "out = sys.argv[1]",
        "import dhcvt.datasets.writer as W\n"
        "import time as _time\n"
        "_header = W.header_line\n"
        "def _slow_header(columns):\n"
        "    sys.stdout.write('opening\\n'); sys.stdout.flush(); _time.sleep(1.0); return _header(columns)\n"
        "W.header_line = _slow_header\n"
        "out = sys.argv[1]",
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS_DIR), env.get("PYTHONPATH", "")])
    proc = subprocess.Popen([sys.executable, "-c", child, str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, cwd=str(out.parent))
    assert proc.stdout.readline() == b"ready\n"
    assert proc.stdout.readline() == b"opening\n"
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr.decode()
    ds = read_dataset(out)
    assert ds.status == "aborted"
    assert ds.reason.startswith("interrupted: ") and words in ds.reason and "opening" in ds.reason
    assert len(ds.data) == 0
