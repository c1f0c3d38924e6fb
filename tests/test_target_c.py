"""The C target control against the Python control on a recorded full CPA run.

The C step (``dhcvt.acquisition.target.c``, exported with the documents baked in by
``dhcvt.acquisition.target.cexport``) is compiled with the system C compiler and fed the raw
counters and set-points of a full 40 s CPA run (report table 5.1: 10 s of initialisation, zero
ratio and spin-up, 30 s of motion) with the hysteresis compensator and the input-motor friction
feed-forward on; its commands must equal the plain-Python step's to 1e-9 relative.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest
from test_target_control import PARAMS, _compensator, _cpa_plan, _run_on_target

from dhcvt.acquisition.sim import SimRig
from dhcvt.acquisition.target.blocks import SAMPLE_DTYPE
from dhcvt.acquisition.target.cexport import build_command, layout_header, replay, write_target_c
from dhcvt.acquisition.target.reference import run_recorded
from dhcvt.acquisition.target.sim_target import run_recorded_compiled

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no system C compiler")


def _build(tmp_path, documents):
    src = tmp_path / "c"
    write_target_c(src, documents)
    exe = str(tmp_path / "replay")
    subprocess.run(build_command(src, exe, CC), check=True, timeout=120, capture_output=True)
    return exe


@pytest.mark.parametrize("kind", ["analytic", "bracketing", None, "analytic+feedback"])
def test_c_control_equals_python_control_on_a_full_cpa_run(tmp_path, kind):
    feedback = kind is not None and kind.endswith("+feedback")
    comp = None if kind is None else _compensator(kind.split("+")[0])
    plan = _cpa_plan(comp, motion_time_s=30.0, ratio_feedback=feedback)
    docs, sp, out = _run_on_target(plan, SimRig(PARAMS, seed=11).target(), block=1000)
    assert out.shape[0] == 40001
    exe = _build(tmp_path, docs)
    counts = np.stack([out["flywheel_counts"], out["load_counts"], out["motor_counts"]], axis=1)
    c_out = replay(exe, sp, counts, str(tmp_path))
    py_out = run_recorded(docs, sp, counts)
    assert c_out.dtype == SAMPLE_DTYPE and c_out.shape == py_out.shape
    worst = 0.0
    for name in SAMPLE_DTYPE.names:
        if name.startswith("truth_"):
            assert np.all(np.isnan(c_out[name]))
            continue
        a, b = py_out[name], c_out[name]
        if a.dtype.kind == "f":
            rel = np.abs(a - b) / np.maximum(np.abs(a), 1e-300)
            rel[(a == 0.0) & (b == 0.0)] = 0.0
            worst = max(worst, float(rel.max()))
            assert rel.max() <= 1e-9, (name, rel.max(), int(rel.argmax()))
        else:
            assert np.array_equal(a, b), name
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


def test_layout_header_names_every_offset_once():
    text = layout_header()
    assert "#define DHCVT_KF_SAFE_TORQUE" in text and "#define DHCVT_CI_SAFE" in text
    names = [line.split()[1] for line in text.splitlines() if line.startswith("#define DHCVT_") and len(line.split()) == 3]
    assert len(names) == len(set(names)) > 100


def test_export_target_c_bakes_the_documents_in_and_builds(tmp_path):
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
    params_c = (out / "dhcvt_target_params.c").read_text()
    assert "0.2468" in params_c and "0.00135" in params_c  # the friction document, baked in
    assert "dhcvt_comp_step" in (out / "dhcvt_comp.c").read_text()
    exe = tmp_path / "replay"
    result = subprocess.run(build_command(out, str(exe), CC) + ["-Wall", "-Wextra", "-pedantic"], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0 and "warning" not in result.stderr, result.stderr
    assert main(["export", str(comp_path)]) != 0  # neither --c nor --target-c
