"""The C reference target (acquisition/remote/c_target/): compiled with the system's C compiler, driven over
protocol v2 on loopback by the Python host.

It speaks the same protocol as ``serve-sim`` with the set-point and sample layouts of
``acquisition.target.blocks``, runs its reference control (report servo form on the motor angle,
ratio set-points through the nominal map) against its loopback hardware stub, and applies the
same fault reactions. Every test is bounded in time (a few seconds of target time).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from dhcvt.acquisition.remote import protocol as P
from dhcvt.acquisition.remote.client import RemoteTarget, TargetFaultError, stream_setpoints
from dhcvt.acquisition.remote.faults import FaultProxy, FaultRule
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.target.blocks import (
    MODE_LOAD_ANGLE,
    MODE_MOTOR_ANGLE,
    MODE_RATIO,
    SAMPLE_DTYPE,
    SETPOINT_DTYPE,
    setpoint_block,
)
from dhcvt.acquisition.target.documents import control_document

C_DIR = Path(__file__).resolve().parents[1] / "acquisition" / "remote" / "c_target"
SOURCES = ["dhcvt_endpoint.c", "dhcvt_wire.c", "dhcvt_blocks.c", "control_minimal.c", "hal_loopback.c"]
CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")

pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on this system")


@pytest.fixture(scope="module")
def binary(tmp_path_factory):
    out = tmp_path_factory.mktemp("c_target") / "dhcvt_reference_target"
    cmd = [CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2", "-o", str(out),
           *(str(C_DIR / s) for s in SOURCES), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return out


@pytest.fixture
def c_target(binary):
    procs = []

    def start(*args):
        proc = subprocess.Popen([str(binary), "--port", "0", "--once", *args], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        procs.append(proc)
        line = proc.stdout.readline()
        assert "listening on" in line, line + proc.stderr.read()
        return line.split("listening on ")[1].split()[0]

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()


@pytest.fixture(scope="module")
def control_doc():
    return json.dumps(control_document(load_rig_params("as-built"))).encode()


def motor_ratio_plan(n):
    """Motor-angle ramp to 20 rad, back, then a ratio set-point of 0.5 (nominal map), drive off."""
    sp = setpoint_block(0, n)
    k = np.arange(n)
    third = n // 3
    sp["control_mode"] = np.where(k < 2 * third, MODE_MOTOR_ANGLE, MODE_RATIO)
    sp["motor_angle_ref_rad"] = 20.0 * np.minimum(k, 2 * third - k).clip(0) / third
    sp["ratio_ref"] = 0.5
    sp["ref_blend"] = np.where(k < 2 * third, 1.0, np.minimum(1.0, (k - 2 * third) / 200.0))
    return sp


def test_handshake_layouts_are_the_target_blocks(c_target):
    with RemoteTarget(c_target()) as target:
        assert target.setpoint_dtype == SETPOINT_DTYPE
        assert target.sample_dtype == SAMPLE_DTYPE
        assert target.mode == "real-time" and target.lookahead_periods == 500
        assert target.telemetry_buffer_periods >= target.lookahead_periods
        assert target.parameters is None  # a real target carries no simulator parameters


def test_upload_is_acknowledged_with_the_documents_sha256(c_target, control_doc):
    """The C SHA-256 (FIPS 180-4) must agree with hashlib on documents of several lengths."""
    with RemoteTarget(c_target()) as target:
        for doc in (b"", b"abc", b"x" * 55, b"y" * 64, b"z" * 119, control_doc, bytes(range(256)) * 300):
            assert target.upload_document("friction", doc) == hashlib.sha256(doc).hexdigest()


@pytest.mark.parametrize("mode", ["real-time", "as-fast-as-asked"])
def test_c_target_completes_a_plan_with_every_sample(c_target, control_doc, mode):
    sp = motor_ratio_plan(3000)
    args = () if mode == "real-time" else ("--as-fast-as-asked",)
    with RemoteTarget(c_target(*args)) as target:
        target.upload_document("control", control_doc)
        target.start()
        t0 = time.monotonic()
        samples = stream_setpoints(target, sp)
        wall_s = time.monotonic() - t0
        st = target.status()
    assert np.array_equal(samples["period"], np.arange(3000))  # the target's counter, no gap
    assert st["state"] == "done" and st["stats"]["periods_executed"] == 3000
    if mode == "real-time":
        assert wall_s > 2.9
    # the reference control tracks: motor angle within 0.5 rad of the ramp after it settles
    angle, cmd = samples["motor_angle_rad"], samples["motor_angle_cmd_rad"]
    assert np.max(np.abs(angle[100:1900] - cmd[100:1900])) < 0.5
    # ratio mode: desired ratio 0.5 reached through the nominal map (the stub has no hysteresis)
    assert abs(samples["ratio_desired"][-1] - 0.5) < 1e-12
    assert abs(angle[-1] - cmd[-1]) < 0.05


def test_c_target_with_5_percent_loss_both_ways_loses_no_sample(c_target, control_doc):
    sp = motor_ratio_plan(2000)
    address = c_target()
    host, port = address.split(":")
    proxy = FaultProxy((host, int(port)), up=FaultRule(drop_probability=0.05, seed=5),
                       down=FaultRule(drop_probability=0.05, seed=6)).start()
    try:
        with RemoteTarget(proxy.address_text) as target:
            target.upload_document("control", control_doc)
            target.start()
            samples = stream_setpoints(target, sp)
            resent = target.link_stats["setpoint_resent"]
            st = target.status()
    finally:
        proxy.stop()
    assert np.array_equal(samples["period"], np.arange(2000))
    assert resent > 0 and st["stats"]["telemetry_resent"] > 0


def test_c_target_fault_reactions(c_target, control_doc):
    with RemoteTarget(c_target()) as target:
        # no control document: START refused, document fault
        with pytest.raises(TargetFaultError, match="no control document uploaded") as info:
            target.start()
        assert info.value.fault == "document"
        target.upload_document("control", control_doc)
        # a mode the reference control cannot follow: command fault, samples up to it kept
        sp = motor_ratio_plan(1200)
        sp["control_mode"][700:] = MODE_LOAD_ANGLE
        target.start()
        got = []
        with pytest.raises(TargetFaultError, match="control_mode 3 at period 700 needs the full target-side"):
            stream_setpoints(target, sp, on_samples=got.append)
        assert np.array_equal(np.concatenate(got)["period"], np.arange(701))
        # underrun: the host stops sending after 600 periods
        target.start()
        target.submit(motor_ratio_plan(600))
        rows = []
        deadline = time.monotonic() + 5.0
        with pytest.raises(TargetFaultError, match="underrun: no set-point for period 600") as info:
            while time.monotonic() < deadline:
                target.pump(0.005)
                rows.append(target.take())
        assert info.value.fault == "underrun" and sum(len(r) for r in rows) == 600
        time.sleep(0.3)  # host silent: the watchdog adds host_gone to the log
        st = target.status()
        assert st["state"] == "fault" and any(line.startswith("host_gone") for line in st["fault_log"])


def test_version_1_hello_is_refused(c_target):
    from dhcvt.acquisition.errors import RigError

    with pytest.raises(RigError, match="client speaks version 1, this target speaks version 2"):
        RemoteTarget(c_target(), protocol_version=1, connect_timeout_s=1.0)
    assert P.PROTOCOL_VERSION == 2


@pytest.fixture(scope="module")
def exported_binary(tmp_path_factory):
    """The reference target built with the exported target-side control (documents baked in)."""
    from dhcvt.acquisition.target.cexport import write_target_c
    from dhcvt.acquisition.target.executor import TargetDocuments

    work = tmp_path_factory.mktemp("c_export")
    documents = TargetDocuments(control=control_document(load_rig_params("as-built")))
    write_target_c(work / "control", documents)
    out = work / "dhcvt_reference_target"
    d = work / "control"
    cmd = [CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-O2", "-ffp-contract=off", "-DDHCVT_TARGET_CONTROL",
           "-I", str(d), *(str(C_DIR / s) for s in ("dhcvt_endpoint.c", "dhcvt_wire.c", "dhcvt_blocks.c",
                                                   "control_target.c", "hal_loopback.c")),
           *(str(d / s) for s in ("dhcvt_target.c", "dhcvt_target_params.c", "dhcvt_comp.c")), "-o", str(out), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return out, documents


def test_c_target_with_the_exported_control_equals_the_python_step(exported_binary):
    """The endpoint runs the exported control step on its stub rig; the Python step on the recorded
    counters and set-points gives the same sample rows (the target-side control is one definition)."""
    from dhcvt.acquisition.target.blocks import DRIVE_OFF
    from dhcvt.acquisition.target.reference import run_recorded

    binary, documents = exported_binary
    proc = subprocess.Popen([str(binary), "--port", "0", "--once"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        address = proc.stdout.readline().split("listening on ")[1].split()[0]
        n = 2500
        sp = setpoint_block(0, n)
        sp["control_mode"] = MODE_RATIO
        sp["drive_mode"] = DRIVE_OFF
        sp["ratio_ref"] = 1.0
        sp["ref_blend"] = np.minimum(1.0, np.arange(n) / 1500.0)
        with RemoteTarget(address) as target:
            target.upload_document("control", json.dumps(documents.control))
            target.start()
            samples = stream_setpoints(target, sp)
            assert "exported target-side control" in target.describe()["target"]["control"]
    finally:
        proc.terminate()
        proc.wait(5)
    assert np.array_equal(samples["period"], np.arange(n))
    counts = np.stack([samples["flywheel_counts"], samples["load_counts"], samples["motor_counts"]], axis=1)
    python = run_recorded(documents, sp, counts)
    for name in ("motor_torque_Nm", "motor_angle_cmd_rad", "ratio_desired", "motor_angle_rad", "status"):
        assert np.allclose(samples[name], python[name], rtol=1e-9, atol=1e-12), name
    assert abs(samples["ratio_desired"][-1] - 1.0) < 1e-9  # the ratio set-point was followed to its end


RATIO_TEST = {"init_time_s": "0.5", "step_ratios": "1,0", "hold_s": "0.3", "ramp_rates_per_s": "2",
              "ramp_ratio_min": "-1.5", "ramp_ratio_max": "1.5"}


def test_c_target_completes_a_plan_from_the_command_line(tmp_path):
    """``dhcvt acquire ratio-test --backend remote`` against the C reference target built with the plan's
    exported control: the plan completes, one row per target period."""
    from dhcvt.acquisition.interlocks import InterlockLimits
    from dhcvt.acquisition.plan import RigInfo
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.target.cexport import write_target_c
    from dhcvt.cli import main
    from dhcvt.datasets.dataset import read_dataset

    params = load_rig_params("as-built")
    documents = make_plan("ratio-test", **RATIO_TEST).begin(
        RigInfo(control_period_s=params.control_period_s, encoders=params.encoders, parameters=params),
        InterlockLimits.from_rig_params(params))
    d = tmp_path / "control"
    write_target_c(d, documents)
    binary = tmp_path / "dhcvt_reference_target"
    cmd = [CC, "-std=c99", "-O2", "-ffp-contract=off", "-DDHCVT_TARGET_CONTROL", "-I", str(d),
           *(str(C_DIR / s) for s in ("dhcvt_endpoint.c", "dhcvt_wire.c", "dhcvt_blocks.c", "control_target.c",
                                      "hal_loopback.c")),
           *(str(d / s) for s in ("dhcvt_target.c", "dhcvt_target_params.c", "dhcvt_comp.c")), "-o", str(binary), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    proc = subprocess.Popen([str(binary), "--port", "0", "--once", "--as-fast-as-asked"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        address = proc.stdout.readline().split("listening on ")[1].split()[0]
        out = tmp_path / "ratio-test"
        options = [x for k, v in RATIO_TEST.items() for x in ("--option", f"{k}={v}")]
        assert main(["acquire", "ratio-test", "--backend", "remote", "--address", address, "--out", str(out),
                     "--quiet", *options]) == 0
    finally:
        proc.terminate()
        proc.wait(5)
    ds = read_dataset(out)
    t = ds.data["t_s"].to_numpy()
    assert ds.status == "complete" and ds.meta["rig"]["backend"] == "remote"
    assert len(t) == round(make_plan("ratio-test", **RATIO_TEST).duration_s() * 1000) + 1
    assert (np.abs(np.diff(t) - 0.001) < 1e-9).all()
    assert not any(c.startswith("truth_") for c in ds.data.columns)  # a hardware target has no truth
