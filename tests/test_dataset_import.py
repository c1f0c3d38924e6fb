"""Import of foreign CSV logs through a column map (datasets/examples: the 20-sim 4C model case)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from dhcvt.datasets.dataset import DatasetError, read_dataset
from dhcvt.datasets.log_import import import_log, load_log_map

EXAMPLES = Path(__file__).resolve().parent.parent / "datasets" / "examples"
LOG = EXAMPLES / "20sim-4c-log.csv"
MAP = EXAMPLES / "20sim-4c-map.toml"


def test_example_log_imports(tmp_path):
    meta = import_log(LOG, MAP, tmp_path / "ds")
    ds = read_dataset(tmp_path / "ds")
    assert meta["status"] == "complete" and ds.experiment == "20sim-4c-example"
    assert ds.meta["rig"]["backend"] == "20-sim 4C"
    assert list(ds.data.columns) == ["t_s", "flywheel_counts", "load_counts", "motor_counts",
                                     "motor_angle_cmd_rad", "ratio_desired"]
    assert len(ds.data) == 40
    row = ds.data.iloc[1]
    # example file line 4: 0.001,12,-3,0.015705,0.047054,0.3
    assert row["t_s"] == pytest.approx(0.001)
    assert row["flywheel_counts"] == 12
    assert row["load_counts"] == 2**32 - 3  # negative count wraps like a 32-bit counter
    assert row["motor_counts"] == round(0.015705 * 2000 / (2 * math.pi))  # rad → counts = 5
    assert row["motor_angle_cmd_rad"] == pytest.approx(0.047054)
    assert ds.counts_per_rev("motor") == 2000
    assert ds.control_period_s == pytest.approx(0.001)
    assert len(ds.meta["import"]["source_sha256"]) == 64


def _write_map(tmp_path, text):
    path = tmp_path / "map.toml"
    path.write_text(text)
    return path


def _map_text(**replace):
    text = MAP.read_text()
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    return text


def test_missing_source_column_names_it(tmp_path):
    path = _write_map(tmp_path, _map_text(**{"'DHCVT\\load_encoder'": "'DHCVT\\load_enc'"}))
    with pytest.raises(DatasetError, match=r"column 'DHCVT\\\\load_enc' \(from map key \[encoders.load\] source\) missing"):
        import_log(LOG, path, tmp_path / "ds")


def test_unknown_map_key_is_named(tmp_path):
    path = _write_map(tmp_path, _map_text(**{"time_scale = 1.0": "time_scael = 1.0"}))
    with pytest.raises(DatasetError, match=r"\[source\] key 'time_scael' unknown"):
        load_log_map(path)


def test_bad_encoder_unit_is_named(tmp_path):
    path = _write_map(tmp_path, _map_text(**{'unit = "rad"': 'unit = "grad"'}))
    with pytest.raises(DatasetError, match=r"\[encoders.motor\] key 'unit' is 'grad'"):
        load_log_map(path)


def test_log_without_an_encoder_imports_and_the_fit_names_the_channel(tmp_path):
    # A log carries the channels it has: without [encoders.flywheel] the dataset has no
    # flywheel counter, and a step that needs the flywheel says which channel is missing.
    from dhcvt.ident.coast_down import coast_downs_of_dataset

    text = _map_text()
    start = text.index("[encoders.flywheel]")
    end = text.index("[encoders.load]")
    path = _write_map(tmp_path, text[:start] + text[end:])
    import_log(LOG, path, tmp_path / "ds")
    ds = read_dataset(tmp_path / "ds")
    assert "flywheel_counts" not in ds.data.columns and "flywheel" not in ds.meta["encoders"]
    assert "load_counts" in ds.data.columns
    with pytest.raises(DatasetError, match=r"'flywheel_counts' and 'flywheel_velocity_rad_per_s' missing"):
        coast_downs_of_dataset(ds)


def test_dataset_column_without_unit_is_rejected(tmp_path):
    path = _write_map(tmp_path, _map_text(**{"[columns.motor_angle_cmd_rad]": "[columns.motor_setpoint]"}))
    with pytest.raises(DatasetError, match="column 'motor_setpoint' carries no unit"):
        load_log_map(path)


def test_time_scale_and_duplicates(tmp_path):
    log = tmp_path / "log.csv"
    log.write_text("ms;a;b;c;r\n0;0;0;0;0.1\n1;1;1;1;0.2\n1;2;2;2;0.3\n3;3;3;3;0.4\n")
    base = (
        '[source]\ndelimiter = ";"\ntime_column = "ms"\ntime_scale = 0.001\n{dup}\n'
        '[encoders.flywheel]\nsource = "a"\ncounts_per_rev = 1000\n'
        '[encoders.load]\nsource = "b"\ncounts_per_rev = 2000\n'
        '[encoders.motor]\nsource = "c"\ncounts_per_rev = 500\n'
        '[columns.ratio_desired]\nsource = "r"\n'
    )
    strict = _write_map(tmp_path, base.format(dup=""))
    with pytest.raises(DatasetError, match="'ms' repeats at line 4 \\(0.001 then 0.001 s\\)"):
        import_log(log, strict, tmp_path / "a")
    (tmp_path / "keep.toml").write_text(base.format(dup='duplicate_times = "keep_last"'))
    import_log(log, tmp_path / "keep.toml", tmp_path / "b")
    ds = read_dataset(tmp_path / "b")
    assert ds.data["t_s"].tolist() == pytest.approx([0.0, 0.001, 0.003])
    assert ds.data["ratio_desired"].tolist() == pytest.approx([0.1, 0.3, 0.4])
    assert ds.counts_per_rev("flywheel") == 1000


def test_non_numeric_source_value(tmp_path):
    log = tmp_path / "log.csv"
    log.write_text(LOG.read_text().replace("0.003,35,", "0.003,x35,", 1))
    # skipped and recorded with its line number; --strict refuses it
    expected = r"1 malformed line\(s\) \(line 6: column '[^']+' is 'x35'; expected a number"
    with pytest.raises(DatasetError, match=expected):
        import_log(log, MAP, tmp_path / "strict", strict=True)
    meta = import_log(log, MAP, tmp_path / "ds")
    assert meta["n_rows"] == 39
    assert meta["import"]["skipped_lines"]["count"] == 1
    assert meta["import"]["skipped_lines"]["lines"][0]["line"] == 6
    assert 0.003 not in read_dataset(tmp_path / "ds").data["t_s"].tolist()
