"""Run loop on the fake rig's target: complete runs, errors, interrupts, flush cadence, progress bar."""

from __future__ import annotations

import io
import json
import re

import pytest
from test_runloop_fakes import ConstantPlan, FakeRig, fake_documents

from dhcvt.acquisition.rig import RigCommand
from dhcvt.acquisition.run_loop import RunResult, run_plan
from dhcvt.acquisition.target.conformance import check_executor
from dhcvt.datasets.dataset import read_dataset


def test_the_fake_target_keeps_the_executor_interface():
    check_executor(lambda: FakeRig().target(), fake_documents())


def test_a_rig_without_a_target_or_a_plan_without_set_points_is_refused(tmp_path):
    class NoTarget:
        control_period_s = 0.001

    with pytest.raises(TypeError, match="has no target"):
        run_plan(NoTarget(), ConstantPlan(), tmp_path / "a", progress=False)

    class PerPeriodPlan:
        name = "per-period"

    with pytest.raises(TypeError, match="'per-period' is not a set-point stream plan"):
        run_plan(FakeRig(), PerPeriodPlan(), tmp_path / "b", progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_complete_run_logs_every_period(tmp_path):
    out = tmp_path / "run"
    rig = FakeRig(watch_dir=out, seed=7, motor_torque_Nm=0.01)
    plan = ConstantPlan(duration_s=0.5, drive_torque_Nm=0.02)
    result = run_plan(rig, plan, out, progress=False)
    assert result.status == "complete" and result.complete
    # 0 … 0.5 s at 1 kHz inclusive: 501 rows
    assert result.n_rows == 501
    assert result.run_time_s == pytest.approx(0.5)
    ds = read_dataset(out)
    assert list(ds.data.columns) == [
        "t_s", "flywheel_counts", "load_counts", "motor_counts",
        "motor_torque_Nm", "drive_torque_cmd_Nm", "ratio_desired",
        "truth_sphere_angle_rad", "truth_flywheel_velocity_rad_per_s",
    ]
    assert ds.experiment == "constant"
    assert ds.parameters["drive_torque_Nm"] == 0.02
    assert ds.meta["control"] == "target"
    assert ds.meta["seed"] == 7
    assert ds.meta["rig"]["backend"] == "fake"
    assert ds.meta["rig"]["parameters"]["reconfiguration"]["motor_torque_limit_Nm"] == 0.5
    assert len(ds.meta["rig"]["parameter_hash"]) == 64
    assert ds.meta["software"]["name"] == "dhcvt"
    assert ds.meta["control_period_s"] == 0.001
    assert ds.counts_per_rev("motor") == 2000 and ds.counter_bits("flywheel") == 32
    # the last command of a complete run is the safe one, the target's and the rig's safe state
    assert rig.safe_state_calls == 1 and rig.target_safe_reasons == ["run complete"]
    assert rig.commands[-1] == RigCommand(0.0, 0.0)
    # truth logged as the target reported it: motor angle after k periods = 500·0.01·k·dt
    assert ds.data["truth_sphere_angle_rad"].iloc[-1] == pytest.approx(500 * 0.01 * 0.5 / 201.57)
    # the flywheel integrates the set-point's drive torque: ω(k) = 0.02/0.01·(k·dt)
    assert ds.data["truth_flywheel_velocity_rad_per_s"].iloc[-1] == pytest.approx(2.0 * 0.5)


def test_plan_done_stops_early(tmp_path):
    result = run_plan(FakeRig(), ConstantPlan(duration_s=1.0, misbehave=(0.2, "done")), tmp_path / "r",
                      progress=False)
    assert result.status == "complete"
    assert result.n_rows == 201
    assert result.reason is None


def test_duration_cap_is_recorded(tmp_path):
    result = run_plan(FakeRig(), ConstantPlan(duration_s=1.0), tmp_path / "r", progress=False,
                      max_duration_s=0.1)
    assert result.n_rows == 101
    assert "planned duration 0.1 s reached" in result.reason


def test_plan_exception_enters_safe_state_then_aborts(tmp_path):
    out = tmp_path / "run"
    rig = FakeRig(watch_dir=out)
    with pytest.raises(ZeroDivisionError):
        run_plan(rig, ConstantPlan(duration_s=1.0, misbehave=(0.1, "raise")), out, progress=False)
    assert rig.safe_state_calls == 1 and rig.meta_status_at_safe_state == "running"
    ds = read_dataset(out)
    assert ds.status == "aborted"
    assert ds.reason == "error: ZeroDivisionError: plan bug"
    assert len(ds.data) == 100


def test_target_exception_enters_safe_state_then_aborts(tmp_path):
    out = tmp_path / "run"
    rig = FakeRig(watch_dir=out, faults={"raise_in_run_block": 0.05})
    with pytest.raises(RuntimeError, match="connection lost"):
        run_plan(rig, ConstantPlan(duration_s=1.0), out, progress=False)
    assert rig.meta_status_at_safe_state == "running"
    assert rig.target_safe_reasons == ["error: RuntimeError"]
    assert read_dataset(out).reason == "error: RuntimeError: fake target: connection lost"


def test_ctrl_c_enters_safe_state_then_aborts(tmp_path):
    out = tmp_path / "run"
    rig = FakeRig(watch_dir=out)
    with pytest.raises(KeyboardInterrupt):
        run_plan(rig, ConstantPlan(duration_s=1.0, misbehave=(0.3, "interrupt")), out, progress=False)
    assert rig.safe_state_calls == 1 and rig.meta_status_at_safe_state == "running"
    ds = read_dataset(out)
    assert ds.status == "aborted" and ds.reason.startswith("interrupted: Ctrl-C")
    assert len(ds.data) == 300


def test_rows_reach_the_os_within_half_a_second_of_run_time(tmp_path):
    """While running, data.csv on disk holds every row older than the flush interval."""
    out = tmp_path / "run"
    seen: list[tuple[float, int]] = []

    def probe(samples):
        t_s = float(samples["period"][-1]) * 0.001  # the block's last period (written after this)
        if t_s > 0:
            lines = (out / "data.csv").read_bytes().count(b"\n") - 1  # minus the header
            seen.append((t_s, lines))

    run_plan(FakeRig(), ConstantPlan(duration_s=2.0, on_block=probe), out, progress=False,
             flush_interval_s=0.5)
    assert len(seen) > 15
    for t_s, rows_on_disk in seen:
        # rows with t ≤ t_s − 0.5 s − one block (this block is not written yet) must be on disk
        assert rows_on_disk >= int((t_s - 0.5 - 0.05) / 0.001), (t_s, rows_on_disk)
    # and the writer does buffer (not one write per block)
    assert any(rows < round(t * 1000) - 50 for t, rows in seen)
    meta_while_running = json.loads((out / "meta.json").read_text())
    assert meta_while_running["status"] == "complete"


def test_existing_dataset_is_not_overwritten(tmp_path):
    out = tmp_path / "run"
    run_plan(FakeRig(), ConstantPlan(duration_s=0.01), out, progress=False)
    with pytest.raises(FileExistsError, match="already holds a dataset"):
        run_plan(FakeRig(), ConstantPlan(duration_s=0.01), out, progress=False)


def test_progress_bar_reports_plan_and_end(tmp_path):
    stream = io.StringIO()
    run_plan(FakeRig(), ConstantPlan(duration_s=0.2), tmp_path / "r", progress=True, progress_stream=stream)
    text = stream.getvalue()
    assert "constant: " in text and "100%|" in text
    # tqdm's [elapsed<remaining, rate] and the live values as postfix
    assert re.search(r"\[\d\d:\d\d<(\d\d:\d\d|\?), ", text)
    assert "flywheel_rad_per_s" in text and "ratio_est" in text
    assert text.rstrip().endswith("constant: complete")


def test_no_progress_output_when_off(tmp_path, capsys):
    run_plan(FakeRig(), ConstantPlan(duration_s=0.05), tmp_path / "r", progress=False)
    assert capsys.readouterr().err == ""


def test_run_result_round_trip(tmp_path):
    result = run_plan(FakeRig(), ConstantPlan(duration_s=0.01), tmp_path / "r", progress=False)
    assert RunResult.from_dict(result.to_dict()) == result


def test_progress_bar_shows_100_percent_when_the_plan_finishes_early(tmp_path):
    stream = io.StringIO()
    run_plan(FakeRig(), ConstantPlan(duration_s=10.0, misbehave=(0.2, "done")), tmp_path / "r",
             progress=True, progress_stream=stream)
    lines = stream.getvalue().strip().splitlines()
    assert "  0%" in lines[0]
    assert "100%" in lines[-2] and "0.2/0.2 s" in lines[-2]


def test_progress_bar_on_abort_names_the_reason(tmp_path):
    stream = io.StringIO()
    run_plan(FakeRig(faults={"motor_torque": 0.1}, fault_value=0.9), ConstantPlan(duration_s=1.0),
             tmp_path / "r", progress=True, progress_stream=stream)
    assert stream.getvalue().strip().splitlines()[-1].startswith("constant: aborted: interlock torque_limit")
