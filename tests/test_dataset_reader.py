"""The dataset reader: round trips and one test per validation rule (datasets/FORMAT.md)."""

from __future__ import annotations

import hashlib
import json
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dhcvt.datasets.dataset import (
    DatasetError,
    column_unit,
    read_dataset,
    read_meta,
    recover_dataset,
    validate_columns,
    write_dataset,
)
from dhcvt.datasets.writer import DatasetWriter

ENC = {"flywheel": (2000, 32), "load": (2000, 32), "motor": (2000, 16)}
COLS = ("t_s", "flywheel_counts", "load_counts", "motor_counts", "motor_angle_cmd_rad",
        "ratio_desired", "truth_sphere_angle_rad")


def _frame(rng, n=50):
    return pd.DataFrame({
        "t_s": np.arange(n) * 0.001,
        "flywheel_counts": rng.integers(0, 2**32, n),
        "load_counts": rng.integers(0, 2**32, n),
        "motor_counts": rng.integers(0, 2**16, n),
        "motor_angle_cmd_rad": rng.normal(size=n),
        "ratio_desired": rng.uniform(-3.5, 3.5, n),
        "truth_sphere_angle_rad": rng.uniform(0.3, 1.1, n),
    })


@pytest.fixture
def dataset_dir(tmp_path, rng):
    path = tmp_path / "ds"
    write_dataset(path, _frame(rng), experiment="unit", parameters={"a": 1}, encoders=ENC)
    return path


def _rewrite_data(path, text):
    """Replace data.csv and fix the checksum and row count so only the content is wrong."""
    raw = text.encode()
    (path / "data.csv").write_bytes(raw)
    meta = json.loads((path / "meta.json").read_text())
    meta["data_sha256"] = hashlib.sha256(raw).hexdigest()
    meta["n_rows"] = max(text.count("\n") - 1, 0)
    (path / "meta.json").write_text(json.dumps(meta))


def _edit_meta(path, **changes):
    meta = json.loads((path / "meta.json").read_text())
    for key, value in changes.items():
        if value is KeyError:
            meta.pop(key)
        else:
            meta[key] = value
    (path / "meta.json").write_text(json.dumps(meta))


def test_round_trip(tmp_path, rng):
    """Counts and t_s come back exactly, other floats to 12 significant digits (FORMAT.md)."""
    frame = _frame(rng)
    write_dataset(tmp_path / "ds", frame, experiment="unit", parameters={"a": 1}, encoders=ENC)
    ds = read_dataset(tmp_path / "ds")
    pd.testing.assert_frame_equal(ds.data, frame, check_dtype=False, check_exact=False, rtol=5e-12, atol=0)
    for exact in ("t_s", "flywheel_counts", "load_counts", "motor_counts"):
        assert (ds.data[exact].to_numpy() == frame[exact].to_numpy()).all(), exact
    assert not (ds.data["ratio_desired"].to_numpy() == frame["ratio_desired"].to_numpy()).all()
    assert ds.data["motor_counts"].dtype == np.int64
    assert ds.status == "complete" and ds.experiment == "unit" and ds.parameters == {"a": 1}
    assert ds.counts_per_rev("load") == 2000 and ds.counter_bits("motor") == 16
    assert ds.truth_columns == ("truth_sphere_angle_rad",)


def test_without_truth_drops_every_truth_column(dataset_dir):
    ds = read_dataset(dataset_dir).without_truth()
    assert not [c for c in ds.data.columns if c.startswith("truth_")]
    assert ds.meta["columns"] == list(ds.data.columns)
    assert ds.meta["truth_removed"] is True
    assert "truth_sphere_angle_rad" in read_dataset(dataset_dir).data.columns  # original untouched


def test_unknown_encoder_is_named(dataset_dir):
    with pytest.raises(DatasetError, match="encoder 'input' not in 'encoders'"):
        read_dataset(dataset_dir).counts_per_rev("input")


def test_missing_directory_and_files(tmp_path, dataset_dir):
    with pytest.raises(DatasetError, match="not a directory"):
        read_dataset(tmp_path / "nope")
    (dataset_dir / "data.csv").unlink()
    with pytest.raises(DatasetError, match=r"data\.csv: file missing"):
        read_dataset(dataset_dir)
    (dataset_dir / "meta.json").unlink()
    with pytest.raises(DatasetError, match=r"meta\.json: file missing"):
        read_dataset(dataset_dir)


def test_checksum_mismatch_is_reported(dataset_dir):
    raw = (dataset_dir / "data.csv").read_bytes()
    (dataset_dir / "data.csv").write_bytes(raw.replace(b"0.001,", b"0.0011,", 1))
    with pytest.raises(DatasetError, match="SHA-256 .* expected .* 'data_sha256'"):
        read_dataset(dataset_dir)


def test_row_count_mismatch_is_reported(dataset_dir):
    _edit_meta(dataset_dir, n_rows=49)
    with pytest.raises(DatasetError, match="holds 50 rows; expected 49"):
        read_dataset(dataset_dir)


@pytest.mark.parametrize("key", ["format_version", "experiment", "columns", "encoders", "status"])
def test_missing_meta_key_is_named(dataset_dir, key):
    _edit_meta(dataset_dir, **{key: KeyError})
    with pytest.raises(DatasetError, match=f"key '{key}' missing"):
        read_dataset(dataset_dir)


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("format_version", 2, "'format_version' is 2; expected 1"),
        ("status", "done", "'status' is 'done'; expected one of"),
        ("n_rows", -1, "'n_rows' is -1"),
        ("data_sha256", "abc", "'data_sha256' is 'abc'"),
        ("experiment", {"name": "", "parameters": {}}, "'experiment.name'"),
        ("control_period_s", 0, "'control_period_s' is 0"),
        ("encoders", {"flywheel": {"counts_per_rev": 0, "counter_bits": 32}}, "encoders.flywheel.counts_per_rev"),
    ],
)
def test_bad_meta_values_are_named(dataset_dir, key, value, message):
    _edit_meta(dataset_dir, **{key: value})
    with pytest.raises(DatasetError, match=message.replace("(", r"\(").replace(".", r"\.")):
        read_dataset(dataset_dir)


def test_meta_not_json(dataset_dir):
    (dataset_dir / "meta.json").write_text("{not json")
    with pytest.raises(DatasetError, match="meta.json: not valid JSON"):
        read_dataset(dataset_dir)


def test_column_renamed_in_data(dataset_dir):
    text = (dataset_dir / "data.csv").read_text().replace("load_counts", "load_cnt", 1)
    _rewrite_data(dataset_dir, text)
    with pytest.raises(DatasetError, match="column 'load_counts' missing"):
        read_dataset(dataset_dir)


def test_column_missing_in_data_and_meta(dataset_dir):
    frame = read_dataset(dataset_dir).data.drop(columns=["motor_counts"])
    _rewrite_data(dataset_dir, frame.to_csv(index=False))
    with pytest.raises(DatasetError, match="column 'motor_counts' missing"):
        read_dataset(dataset_dir)


def test_column_without_unit_is_rejected(tmp_path, rng):
    frame = _frame(rng).rename(columns={"motor_angle_cmd_rad": "motor_angle_cmd"})
    with pytest.raises(DatasetError, match="column 'motor_angle_cmd' carries no unit"):
        write_dataset(tmp_path / "ds", frame, experiment="unit", parameters={}, encoders=ENC)


@pytest.mark.parametrize(
    "name, unit",
    [("t_s", "s"), ("motor_torque_Nm", "N·m"), ("flywheel_velocity_rad_per_s", "rad/s"),
     ("accel_rad_per_s2", "rad/s^2"), ("truth_ratio", "dimensionless"), ("speed", None),
     ("belt_stiffness_N_per_m", "N/m"), ("_s", None)],
)
def test_column_unit(name, unit):
    assert column_unit(name) == unit


def test_time_must_increase(dataset_dir):
    lines = (dataset_dir / "data.csv").read_text().splitlines(keepends=True)
    lines[10] = lines[9]  # duplicated sample
    _rewrite_data(dataset_dir, "".join(lines))
    with pytest.raises(DatasetError, match="'t_s' repeats at row 9 "):
        read_dataset(dataset_dir)
    lines[10] = "0.0" + lines[10][lines[10].index(","):]
    _rewrite_data(dataset_dir, "".join(lines))
    with pytest.raises(DatasetError, match="'t_s' decreases at row 9 "):
        read_dataset(dataset_dir)


def test_nan_is_rejected_with_column_and_row(dataset_dir):
    lines = (dataset_dir / "data.csv").read_text().splitlines(keepends=True)
    cells = lines[5].rstrip("\n").split(",")
    cells[5] = "nan"
    lines[5] = ",".join(cells) + "\n"
    _rewrite_data(dataset_dir, "".join(lines))
    with pytest.raises(DatasetError, match="column 'ratio_desired' row 4 \\(line 6\\) is nan"):
        read_dataset(dataset_dir)


def test_bad_count_is_rejected(dataset_dir):
    lines = (dataset_dir / "data.csv").read_text().splitlines(keepends=True)
    cells = lines[7].rstrip("\n").split(",")
    cells[3] = "1.5"
    lines[7] = ",".join(cells) + "\n"
    _rewrite_data(dataset_dir, "".join(lines))
    with pytest.raises(DatasetError, match="column 'motor_counts' line 8 is '1.5'; expected an unsigned integer"):
        read_dataset(dataset_dir)


def test_count_above_counter_width_is_rejected(dataset_dir):
    lines = (dataset_dir / "data.csv").read_text().splitlines(keepends=True)
    cells = lines[2].rstrip("\n").split(",")
    cells[3] = str(2**16)
    lines[2] = ",".join(cells) + "\n"
    _rewrite_data(dataset_dir, "".join(lines))
    with pytest.raises(DatasetError, match="'motor_counts' row 1 .* below 2\\*\\*16"):
        read_dataset(dataset_dir)


def test_ragged_line_is_reported(dataset_dir):
    text = (dataset_dir / "data.csv").read_text()
    _rewrite_data(dataset_dir, text + "0.5,1,2\n")
    with pytest.raises(DatasetError, match="line 52 has 3 fields; expected 7"):
        read_dataset(dataset_dir)


def test_validate_columns_rules():
    validate_columns(COLS)
    with pytest.raises(DatasetError, match="first column is 'load_counts'"):
        validate_columns(("load_counts", "t_s"))
    with pytest.raises(DatasetError, match="appears more than once"):
        validate_columns(COLS + ("ratio_desired",))
    with pytest.raises(DatasetError, match="'extra_counts' ends in '_counts'"):
        validate_columns(COLS + ("extra_counts",))


def test_running_dataset_needs_allow_incomplete(tmp_path):
    out = tmp_path / "run"
    w = DatasetWriter(out, COLS, experiment="unit", parameters={}, encoders=ENC).open()
    for k in range(10):
        w.append((k * 0.001, k, k, k, 0.0, 0.5, 0.9))
    w.flush()
    w._fh.write(b"0.01,10,10")  # a partial line, as a killed writer leaves it
    with pytest.raises(DatasetError, match="'status' is 'running'.*allow_incomplete=True"):
        read_dataset(out)
    ds = read_dataset(out, allow_incomplete=True)
    assert ds.status == "aborted" and "incomplete" in ds.reason
    assert len(ds.data) == 10 and ds.meta["n_rows"] == 10
    assert read_meta(out)["status"] == "running"  # the reader did not touch the files
    # the writer (this process) is alive: recovering under a live run is refused
    with pytest.raises(DatasetError, match="key 'writer' names process .* still running"):
        recover_dataset(out)
    meta = recover_dataset(out, force=True)
    assert meta["status"] == "aborted" and "dropped a partial line of 10 bytes" in meta["reason"]
    assert not (out / "data.csv").read_bytes().endswith(b"0.01,10,10")
    ds2 = read_dataset(out)
    assert len(ds2.data) == 10 and ds2.status == "aborted"
    assert recover_dataset(out) == read_meta(out)  # idempotent on a closed dataset


def test_recover_without_data_file(tmp_path):
    out = tmp_path / "run"
    w = DatasetWriter(out, COLS, experiment="unit", parameters={}, encoders=ENC).open()
    w._fh.close()
    (out / "data.csv").unlink()
    meta = recover_dataset(out, force=True)
    assert meta["n_rows"] == 0
    assert list(read_dataset(out).data.columns) == list(COLS)


def test_writer_refuses_bad_flush_interval_and_row_length(tmp_path):
    with pytest.raises(ValueError, match="flush_interval_s"):
        DatasetWriter(tmp_path / "a", COLS, experiment="u", parameters={}, encoders=ENC,
                      flush_interval_s=0.6).open()
    w = DatasetWriter(tmp_path / "b", COLS, experiment="u", parameters={}, encoders=ENC).open()
    with pytest.raises(ValueError, match="row has 2 values; expected 7"):
        w.append((0.0, 1))


def test_reader_and_import_do_not_import_acquisition():
    """The dataset format stands below both users of it (DESIGN §2: one-way dependencies):
    reading and importing datasets imports neither acquisition nor identification."""
    import subprocess
    import sys

    code = (
        "import sys, dhcvt.datasets.dataset, dhcvt.datasets.log_import, dhcvt.datasets.writer; "
        "bad = sorted(m for m in sys.modules if m.split('.')[:2] in (['dhcvt', 'acquisition'], ['dhcvt', 'ident'])); "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr


def test_recover_partial_header(tmp_path):
    """Killed while writing the header: recovery restores it from meta.json, zero rows."""
    out = tmp_path / "run"
    w = DatasetWriter(out, COLS, experiment="unit", parameters={}, encoders=ENC).open()
    w._fh.close()
    (out / "data.csv").write_bytes(b"t_s,flywh")
    meta = recover_dataset(out, force=True)
    assert meta["n_rows"] == 0
    assert (out / "data.csv").read_text() == ",".join(COLS) + "\n"


_finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=60, deadline=None)
@given(
    rows=st.lists(
        st.tuples(st.floats(1e-6, 10.0), st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1),
                  st.integers(0, 2**16 - 1), _finite, _finite, _finite),
        min_size=0, max_size=30,
    )
)
def test_writer_round_trip_property(rows):
    """Any finite rows: counts and t_s come back exactly, floats within 12 significant digits."""
    t = np.cumsum([r[0] for r in rows]) if rows else np.array([])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ds"
        with DatasetWriter(out, COLS, experiment="prop", parameters={}, encoders=ENC) as w:
            for ti, r in zip(t, rows, strict=True):
                w.append((float(ti), *r[1:]))
        ds = read_dataset(out)
    assert len(ds.data) == len(rows)
    if rows:
        assert (ds.data["t_s"].to_numpy() == t).all()
        for j, name in enumerate(COLS[1:4], start=1):
            assert ds.data[name].tolist() == [r[j] for r in rows]
        for j, name in enumerate(COLS[4:], start=4):
            expected = np.array([r[j] for r in rows])
            np.testing.assert_allclose(ds.data[name].to_numpy(), expected, rtol=5e-12, atol=0)
