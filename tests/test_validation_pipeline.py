"""The whole pipeline on the simulated as-built rig (the validation's acceptance checks), shortened.

``run_demo(profile="quick")`` acquires identification runs through the encoders, fits friction
and hysteresis on them (no truth), exports, and validates with compensation off and on. The
assertions are the acceptance inequalities on the numbers this run computed.
"""

from __future__ import annotations

import json

import pytest

from dhcvt.validation.pipeline import run_demo
from dhcvt.validation.runs import acceptance_checks
from dhcvt.cli import main

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    lines: list[str] = []
    return run_demo(out, profile="quick", log=lines.append), lines


def test_uncompensated_run_reproduces_the_report_failure(demo):
    result, _ = demo
    off = result.validation.metrics["cpa-off"]
    # report §5.3, eq. 5.2: 12/40 = 0.3 at zero commanded ratio; the flywheel empty in ≈1.5 s
    assert 0.2 <= off["zero_phase_effective_ratio"] <= 0.4
    assert off["flywheel_run_down_s"] <= 3.0
    assert off["zero_phase_load_travel_rad"] > 10.0


def test_hysteresis_compensation_removes_the_zero_ratio_offset(demo):
    result, _ = demo
    m = result.validation.metrics
    assert abs(m["cpa-hysteresis"]["zero_phase_effective_ratio"]) <= 0.03
    assert abs(m["cpa-hysteresis"]["zero_phase_load_travel_rad"]) < 0.1 * m["cpa-off"]["zero_phase_load_travel_rad"]
    gain = m["staircase-off"]["ratio_error_rms"] / m["staircase-hysteresis"]["ratio_error_rms"]
    assert gain >= 10.0
    assert m["staircase-hysteresis"]["loop_width_at_zero"] < 0.1 * m["staircase-off"]["loop_width_at_zero"]


def test_friction_feed_forward_keeps_the_motion_going_and_tracking(demo):
    result, _ = demo
    m = result.validation.metrics
    both, fr = m["cpa-both"], m["cpa-friction"]
    assert both["controllable_motion_s"] >= 20.0
    assert both["tracking_rms_rad"] <= 2e-3
    assert both["tracking_rms_rad"] <= fr["tracking_rms_rad"]
    # the input motor supplied energy during the motion; the flywheel did not run down
    assert both["drive_work_motion_J"] > 0.0
    assert both["flywheel_run_down_s"] >= 20.0
    # energy accounting (simulator truth check): the motor's work, set from the *identified*
    # friction, matches the friction energy the drive train really lost within 5 %
    assert both["drive_work_over_friction_loss"] == pytest.approx(1.0, abs=0.05)
    # without feed-forward the flywheel's ≈10.4 J (report eq. 3.4) is what friction takes
    hy = m["cpa-hysteresis"]
    assert hy["truth_friction_loss_motion_J"] == pytest.approx(hy["flywheel_energy_at_motion_start_J"], rel=0.15)


def test_ratio_feedback_runs_stand_beside_the_feed_forward_alone(demo):
    """Report §6.2 rec. 1: feed-forward + PI on the measured ratio vs the feed-forward alone."""
    result, _ = demo
    m = result.validation.metrics
    ff, fb = m["staircase-hysteresis"], m["staircase-feedback"]
    assert fb["ratio_feedback"] and not ff["ratio_feedback"]
    assert fb["ratio_error_rms"] <= 0.5 * ff["ratio_error_rms"]
    assert fb["overshoot_max"] <= 0.05
    cpa_fb = m["cpa-feedback"]
    assert cpa_fb["ratio_feedback"] and abs(cpa_fb["zero_phase_effective_ratio"]) <= 0.03
    assert cpa_fb["controllable_motion_s"] >= 20.0
    names = [c.name for c in result.validation.checks]
    assert any(n.startswith("staircase-feedback vs") for n in names)
    assert any(n.startswith("staircase-feedback: largest overshoot") for n in names)


def test_outputs_are_written_and_consistent(demo):
    result, lines = demo
    with open(f"{result.validation.out_dir}/metrics.json", encoding="utf-8") as fh:
        metrics = json.load(fh)
    assert metrics["all_checks_passed"] == all(c["passed"] for c in metrics["checks"])
    # metrics.json's checks are what acceptance_checks computes from its runs
    recomputed = [c.to_dict() for c in acceptance_checks(metrics["runs"])]
    assert [c["name"] for c in recomputed] == [c["name"] for c in metrics["checks"]]
    html = open(result.report_path, encoding="utf-8").read()
    assert html.count("data:image/png;base64,") >= 3
    assert "cpa-both" in html
    assert any(p.endswith(".c") for p in result.c_files) and any(p.endswith(".h") for p in result.c_files)
    assert lines[0].startswith("[1/5]") and any(line.startswith("[5/5]") for line in lines)


def test_validate_cli_names_a_missing_compensator(tmp_path, capsys):
    code = main(["validate", "--backend", "sim", "--compensator", str(tmp_path / "none.json"), "--out", str(tmp_path / "v")])
    assert code == 1
    err = capsys.readouterr().err
    assert "compensator" in err and "none.json" in err
    assert "Traceback" not in err


def test_demo_refuses_to_mix_with_previous_outputs(tmp_path, capsys):
    (tmp_path / "fit").mkdir()
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["demo", "--out", str(tmp_path), "--quick"]) == 1
    err = capsys.readouterr().err
    assert "--overwrite" in err and "fit" in err
    assert (tmp_path / "notes.txt").read_text() == "mine"
