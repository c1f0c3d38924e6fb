"""``dhcvt datasets ls|show|recover|import`` on datasets made with the fake rig."""

from __future__ import annotations

import json
from pathlib import Path

from test_runloop_fakes import ConstantPlan, FakeRig

from dhcvt.acquisition.run_loop import run_plan
from dhcvt.cli import main
from dhcvt.datasets.dataset import read_dataset, read_meta
from dhcvt.datasets.writer import DatasetWriter

EXAMPLES = Path(__file__).resolve().parent.parent / "datasets" / "examples"
ENC = {"flywheel": (2000, 32), "load": (2000, 32), "motor": (2000, 32)}
COLS = ("t_s", "flywheel_counts", "load_counts", "motor_counts", "ratio_desired")


def _killed_run(path: Path, n_rows: int = 20) -> None:
    """A dataset as a SIGKILLed writer leaves it: status running, partial last line."""
    w = DatasetWriter(path, COLS, experiment="unit", parameters={}, encoders=ENC).open()
    for k in range(n_rows):
        w.append((k * 0.001, k, k, k, 0.0))
    w.flush()
    w._fh.write(b"0.02,20,2")
    w._fh.close()


def test_ls_lists_status_experiment_and_rows(tmp_path, capsys):
    run_plan(FakeRig(), ConstantPlan(duration_s=0.1), tmp_path / "a", progress=False)
    run_plan(FakeRig(faults={"motor_torque": 0.05}, fault_value=0.9), ConstantPlan(duration_s=0.5),
             tmp_path / "b", progress=False)
    _killed_run(tmp_path / "c")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "meta.json").write_text("{broken")
    assert main(["datasets", "ls", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["DATASET", "STATUS", "EXPERIMENT", "ROWS", "RUN_S", "BACKEND/NOTE"]
    rows = {line.split()[0]: line.split() for line in lines[1:]}
    assert rows["a"][1:4] == ["complete", "constant", "101"]
    assert rows["b"][1:4] == ["aborted", "constant", "50"]
    assert rows["c"][1] == "running"
    assert rows["d"][1] == "invalid"


def test_ls_verify_catches_a_corrupted_file(tmp_path, capsys):
    run_plan(FakeRig(), ConstantPlan(duration_s=0.1), tmp_path / "a", progress=False)
    with open(tmp_path / "a" / "data.csv", "ab") as fh:
        fh.write(b"junk\n")
    assert main(["datasets", "ls", str(tmp_path)]) == 0
    assert "complete" in capsys.readouterr().out  # metadata alone looks fine
    assert main(["datasets", "ls", "--verify", str(tmp_path)]) == 0
    assert "invalid" in capsys.readouterr().out


def test_show_prints_metadata_and_units(tmp_path, capsys):
    run_plan(FakeRig(seed=5), ConstantPlan(duration_s=0.1), tmp_path / "a", progress=False)
    assert main(["datasets", "show", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "experiment   constant" in out and "status       complete" in out
    assert "rows         101" in out and "seed 5" in out and "OK" in out
    assert "truth_flywheel_velocity_rad_per_s" in out and "rad/s" in out
    assert main(["datasets", "show", "--json", str(tmp_path / "a")]) == 0
    assert json.loads(capsys.readouterr().out)["n_rows"] == 101


def test_show_incomplete_dataset_says_so(tmp_path, capsys):
    _killed_run(tmp_path / "c")
    assert main(["datasets", "show", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "status       running" in out and "rows         20" in out and "datasets recover" in out


def test_recover_marks_aborted(tmp_path, capsys):
    _killed_run(tmp_path / "c")
    # the "killed" writer is this very process, so plain recover refuses; --force overrides
    assert main(["datasets", "recover", str(tmp_path / "c")]) == 1
    assert "still running" in capsys.readouterr().err
    assert main(["datasets", "recover", "--force", str(tmp_path / "c")]) == 0
    assert "marked 'aborted', 20 rows kept" in capsys.readouterr().out
    assert read_dataset(tmp_path / "c").status == "aborted"
    assert main(["datasets", "recover", str(tmp_path / "c")]) == 0
    assert "already closed" in capsys.readouterr().out


def test_recover_of_a_non_dataset_is_a_one_line_error(tmp_path, capsys):
    assert main(["datasets", "recover", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "DatasetError" in err and "meta.json: file missing" in err and err.count("\n") == 1


def test_import_example(tmp_path, capsys):
    out = tmp_path / "imp"
    code = main(["datasets", "import", str(EXAMPLES / "20sim-4c-log.csv"),
                 "--map", str(EXAMPLES / "20sim-4c-map.toml"), "--out", str(out)])
    assert code == 0
    assert "imported 40 rows" in capsys.readouterr().out
    assert read_meta(out)["experiment"]["name"] == "20sim-4c-example"
    # a second import into the same directory is refused, not overwritten
    assert main(["datasets", "import", str(EXAMPLES / "20sim-4c-log.csv"),
                 "--map", str(EXAMPLES / "20sim-4c-map.toml"), "--out", str(out)]) == 1
    assert "already holds a dataset" in capsys.readouterr().err
