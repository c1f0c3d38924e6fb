"""``dhcvt acquire`` end to end on the simulator (SimRig and the real plans)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from dhcvt.acquisition.plans import PLAN_NAMES
from dhcvt.cli import main
from dhcvt.datasets.dataset import read_dataset

RIGS_DIR = Path(__file__).resolve().parent.parent / "acquisition" / "rigs"

# the shortest real experiment: one coast-down from 15 rad/s after a 0.5 s initialisation
SHORT_SPIN_DOWN = ["--option", "speeds_rad_per_s=15", "--option", "init_time_s=0.5"]


def test_help_lists_every_plan(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["acquire", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in PLAN_NAMES:
        assert re.search(rf"^\s+{re.escape(name)}\s+\S", out, re.M), name
    assert "--backend" in out and "--quiet" in out and "KEY=VALUE" in out


def test_spin_down_on_the_simulator(tmp_path, capsys):
    out = tmp_path / "sd"
    code = main(["acquire", "spin-down", "--backend", "sim", "--seed", "3", "--out", str(out), "--quiet",
                 *SHORT_SPIN_DOWN])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert captured.err == ""  # --quiet: no progress bar
    assert "complete" in captured.out
    ds = read_dataset(out)
    assert ds.status == "complete" and ds.experiment == "spin-down"
    assert ds.parameters["speeds_rad_per_s"] == [15.0]
    assert ds.meta["seed"] == 3 and ds.meta["rig"]["backend"] == "sim"
    assert ds.meta["rig"]["parameters"]["name"] == "as-built"
    assert ds.meta["software"]["git_commit"] is None or len(ds.meta["software"]["git_commit"]) == 40
    assert {"flywheel_counts", "load_counts", "motor_counts"} <= set(ds.data.columns)
    assert ds.truth_columns and not ds.without_truth().truth_columns
    # the flywheel was spun up to ≈15 rad/s and coasted down (truth, as the simulator knew it)
    assert ds.data["truth_flywheel_velocity_rad_per_s"].max() == pytest.approx(15.0, rel=0.1)


def test_progress_bar_on_stderr_and_truth_selection(tmp_path, capsys):
    out = tmp_path / "sd"
    code = main(["acquire", "spin-down", "--backend", "sim", "--out", str(out), *SHORT_SPIN_DOWN,
                 "--truth", "flywheel_velocity_rad_per_s"])
    assert code == 0
    err = capsys.readouterr().err
    assert "spin-down: " in err and "100%|" in err and " s [" in err  # tqdm's line, run time in s
    assert read_dataset(out).truth_columns == ("truth_flywheel_velocity_rad_per_s",)


def test_overspeed_interlock_end_to_end(tmp_path, capsys):
    """A rig file with a 10 rad/s overspeed limit: spinning up to 15 rad/s must trip it."""
    text = (RIGS_DIR / "as-built.toml").read_text()
    text, n = re.subn(r"(?m)^max_flywheel_speed_rad_per_s\s*=\s*[0-9.eE+-]+", "max_flywheel_speed_rad_per_s = 10.0", text)
    assert n == 1
    rig_file = tmp_path / "slow.toml"
    rig_file.write_text(text)
    out = tmp_path / "sd"
    code = main(["acquire", "spin-down", "--backend", "sim", "--rig", str(rig_file), "--out", str(out),
                 "--quiet", *SHORT_SPIN_DOWN])
    err = capsys.readouterr().err
    assert code == 1
    assert "run aborted: interlock overspeed" in err
    ds = read_dataset(out)
    assert ds.status == "aborted" and ds.reason.startswith("interlock overspeed:")
    assert ds.data["truth_flywheel_velocity_rad_per_s"].iloc[-1] == pytest.approx(10.0, abs=1.0)
    assert ds.meta["rig"]["parameters"]["max_flywheel_speed_rad_per_s"] == 10.0


@pytest.mark.parametrize(
    "args, message",
    [(["--option", "no_equals"], "expected KEY=VALUE"),
     (["--option", "bogus=1"], "bogus"),
     (["--truth", " , "], "--truth"),
     (["--truth", "no_such_channel"], "'no_such_channel' not reported by the rig")],
)
def test_bad_arguments_are_one_line_errors(tmp_path, capsys, args, message):
    code = main(["acquire", "spin-down", "--backend", "sim", "--out", str(tmp_path / "r"), "--quiet", *args])
    err = capsys.readouterr().err
    assert code == 1
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_unknown_plan_is_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["acquire", "nope", "--backend", "sim", "--out", str(tmp_path / "r")])
    assert exc.value.code == 2
    assert "invalid choice: 'nope'" in capsys.readouterr().err
