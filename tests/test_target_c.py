"""The C control step against the Python control on a recorded full CPA run, and its validator.

The C step (``dhcvt.acquisition.target`` ``c/``, exported by ``dhcvt.acquisition.target.cexport``
with the documents packed into a layout read at run time) is compiled with the system C compiler
into a replay tool and fed the raw counters and set-points of a full 40 s CPA run (report table
5.1: 10 s of initialisation, zero ratio and spin-up, 30 s of motion) with the hysteresis
compensator of every family and the input-motor friction feed-forward on; its commands must equal
the plain-Python step's to 1e-9 relative. The same binary refuses a layout it cannot run (wrong
schema, unknown family, a NaN weight) with a one-line reason.
"""

from __future__ import annotations

import shutil
import struct
import subprocess

import numpy as np
import pytest
from test_target_control import PARAMS, _compensator, _cpa_plan, _run_on_target
from test_target_model_families import assert_same_outputs, family_compensator

from dhcvt.acquisition.target import layout as L
from dhcvt.acquisition.target.blocks import SAMPLE_DTYPE
from dhcvt.acquisition.target.cexport import LAYOUT_FILE, build_command, replay, write_target_c
from dhcvt.acquisition.target.cstep import CStep, LayoutError, check_layout
from dhcvt.acquisition.target.reference import run_recorded
from dhcvt.acquisition.target.sim_target import SimTarget, run_recorded_compiled

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no system C compiler")


def _build(tmp_path, documents):
    src = tmp_path / "c"
    write_target_c(src, documents)
    exe = str(tmp_path / "replay")
    subprocess.run(build_command(src, exe, CC), check=True, timeout=120, capture_output=True)
    return exe, str(src / LAYOUT_FILE)


def _comp(kind):
    if kind is None:
        return None
    if kind in ("analytic", "bracketing"):
        return _compensator(kind)
    return family_compensator(kind)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["analytic", "generalized", "modified", "preisach", None, "analytic+feedback"])
def test_c_control_equals_python_control_on_a_full_cpa_run(tmp_path, kind):
    feedback = kind is not None and kind.endswith("+feedback")
    comp = _comp(None if kind is None else kind.split("+")[0])
    plan = _cpa_plan(comp, motion_time_s=30.0, ratio_feedback=feedback)
    docs, sp, out = _run_on_target(plan, SimTarget(PARAMS, seed=11), block=1000)
    assert out.shape[0] == 40001
    exe, layout_path = _build(tmp_path, docs)
    counts = np.stack([out["flywheel_counts"], out["load_counts"], out["motor_counts"]], axis=1)
    c_out = replay(exe, layout_path, sp, counts, str(tmp_path))
    py_out = run_recorded(docs, sp, counts)
    assert c_out.dtype == SAMPLE_DTYPE and c_out.shape == py_out.shape
    for name in SAMPLE_DTYPE.names:
        if name.startswith("truth_"):
            assert np.all(np.isnan(c_out[name]))
            continue
        a, b = py_out[name], c_out[name]
        if a.dtype.kind == "f":
            rel = np.abs(a - b) / np.maximum(np.abs(a), 1e-300)
            rel[(a == 0.0) & (b == 0.0)] = 0.0
            assert rel.max() <= 1e-9, (name, rel.max(), int(rel.argmax()))
        else:
            assert np.array_equal(a, b), name
    # the in-process software-in-the-loop run commanded what the Python step commands
    assert_same_outputs(py_out, out)
    # it is the compensated, friction-compensated run: the hook and the feed-forward acted
    if kind is not None:
        assert np.ptp(py_out["motor_angle_cmd_rad"]) > 1.0
    assert np.any(py_out["drive_torque_Nm"][py_out["phase_index"] == 3] > 0.0)
    if feedback:  # the ratio feedback (report §6.2 rec. 1) was in the documents and acted
        assert docs.control["ratio_feedback"] is not None
        control = dict(docs.control)
        control["ratio_feedback"] = None
        from dhcvt.acquisition.target.executor import TargetDocuments

        plain = run_recorded(TargetDocuments(control, docs.compensator, docs.friction, docs.objects), sp, counts)
        assert np.max(np.abs(plain["motor_angle_cmd_rad"] - py_out["motor_angle_cmd_rad"])) > 1e-3
    # and the compiled step agrees with both
    compiled = run_recorded_compiled(docs, sp, counts)
    np.testing.assert_allclose(compiled["motor_torque_Nm"], c_out["motor_torque_Nm"], rtol=1e-9, atol=0.0)


def _layout_docs():
    plan = _cpa_plan(family_compensator("classical"), motion_time_s=0.2)
    docs, sp, out = _run_on_target(plan, SimTarget(PARAMS, seed=3), block=500)
    counts = np.stack([out["flywheel_counts"], out["load_counts"], out["motor_counts"]], axis=1)
    return docs, sp, counts


def _with_header(layout: bytes, **fields) -> bytes:
    h = L.header_fields(layout)
    h.update(fields)
    head = struct.pack("<8s8I", h["magic"], h["schema"], h["total_bytes"], h["n_ki"], h["n_kf"], h["family"],
                       h["inverse"], h["n_channels"], h["n_envelope"])
    return head + layout[len(head):]


def _nan_weight(layout: bytes) -> bytes:
    h = L.header_fields(layout)
    n = h["n_channels"]
    start = 40 + 8 * (L.N_KI + L.N_KF) + 8 * 8 + 8 * (3 * n)  # scalars, then P rows 0..2, then weights
    return layout[:start] + struct.pack("<d", float("nan")) + layout[start + 8:]


def test_the_validator_refuses_what_it_cannot_run_with_a_one_line_reason(tmp_path):
    docs, sp, counts = _layout_docs()
    good = L.pack_documents(docs)
    assert check_layout(good) is None
    bad = {
        "schema version 2; this target runs schema version 1": _with_header(good, schema=2),
        "unknown model family 9": _with_header(good, family=9),
        "channel 0 weight is nan": _nan_weight(good),
        "not a dhcvt layout": b"NOTALAYO" + good[8:],
        "bytes received": good[:-8],
    }
    exe, layout_path = _build(tmp_path, docs)
    for expected, layout in bad.items():
        reason = check_layout(layout)
        assert reason is not None and expected in reason and "\n" not in reason, (expected, reason)
        with pytest.raises(LayoutError, match=expected.split(";")[0]):
            CStep(layout)
        path = tmp_path / "bad.bin"
        path.write_bytes(layout)
        with pytest.raises(ValueError, match=expected.split(";")[0]):  # the same binary, the same reason
            replay(exe, str(path), sp, counts, str(tmp_path))
    # and the good one replays in that binary as the Python step commands
    assert_same_outputs(run_recorded(docs, sp, counts), replay(exe, layout_path, sp, counts, str(tmp_path)))


def test_one_replay_binary_runs_layouts_of_two_families(tmp_path):
    exe = None
    for kind in ("preisach", "generalized"):
        plan = _cpa_plan(family_compensator(kind), motion_time_s=0.5)
        docs, sp, out = _run_on_target(plan, SimTarget(PARAMS, seed=3), block=500)
        counts = np.stack([out["flywheel_counts"], out["load_counts"], out["motor_counts"]], axis=1)
        if exe is None:
            exe, _ = _build(tmp_path, docs)
        path = tmp_path / f"{kind}.bin"
        path.write_bytes(L.pack_documents(docs))
        assert_same_outputs(run_recorded(docs, sp, counts), replay(exe, str(path), sp, counts, str(tmp_path)))


def test_export_target_c_packs_the_documents_into_a_layout_and_builds(tmp_path):
    import json

    from test_target_control import _forward

    from dhcvt.cli import main
    from dhcvt.hysteresis.io import save_compensator

    comp_path = tmp_path / "comp.json"
    save_compensator(comp_path, _forward(), input_name="motor_angle_rad", input_unit="rad",
                     output_name="sphere_angle_rad", output_unit="rad", valid_input_range=(-130.0, 60.0))
    friction_path = tmp_path / "friction.json"
    friction_path.write_text(json.dumps({"input": {"coulomb_torque_Nm": 0.2468, "viscous_Nm_s_per_rad": 0.00135}}))
    out = tmp_path / "target"
    assert main(["export", str(comp_path), "--target-c", str(out), "--friction", str(friction_path)]) == 0
    layout = (out / LAYOUT_FILE).read_bytes()
    kf = np.frombuffer(layout, dtype="<f8", count=L.N_KF, offset=40 + 8 * L.N_KI)
    assert kf[L.KF_IN_C] == 0.2468 and kf[L.KF_IN_V] == 0.00135  # the friction document, in the layout
    assert L.FAMILY_NAMES[L.header_fields(layout)["family"]] == "classical PI"
    exe = tmp_path / "replay"
    result = subprocess.run(build_command(out, str(exe), CC) + ["-Wall", "-Wextra", "-pedantic"], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0 and "warning" not in result.stderr, result.stderr
    assert main(["export", str(comp_path)]) != 0  # neither --c nor --target-c
