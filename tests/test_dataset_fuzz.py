"""Property test: fuzzed dataset files never cause anything but a DatasetError.

Each example starts from a small valid dataset and applies one or more mutations: truncation,
NaN/garbage cells, missing or renamed columns, duplicated or decreasing time, random bytes,
garbage metadata (random JSON in place of the document or of one key). Half the time the
checksum and row count are recomputed so the deeper checks are reached. ``read_dataset``
(with and without ``allow_incomplete``) and ``recover_dataset`` must either succeed with valid
data or raise ``DatasetError``.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dhcvt.datasets.dataset import DatasetError, read_dataset, recover_dataset, write_dataset

ENC = {"flywheel": (2000, 32), "load": (2000, 32), "motor": (2000, 32)}

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=12,
)

META_KEYS = ["format", "format_version", "experiment", "columns", "encoders", "rig", "software",
             "start_time_utc", "status", "reason", "n_rows", "data_sha256", "control_period_s"]

mutation = st.one_of(
    st.tuples(st.just("truncate_data"), st.floats(0, 1)),
    st.tuples(st.just("truncate_meta"), st.floats(0, 1)),
    st.tuples(st.just("cell"), st.integers(0, 30), st.integers(0, 6),
              st.sampled_from(["nan", "", "abc", "inf", "-inf", "1e400", "-3", "1.5", "99999999999999999999999", '"7"'])),
    st.tuples(st.just("drop_column"), st.integers(0, 6)),
    st.tuples(st.just("rename_column"), st.integers(0, 6), st.sampled_from(["x", "t", "speed", "load_counts", "a_s", ""])),
    st.tuples(st.just("duplicate_row"), st.integers(1, 30)),
    st.tuples(st.just("swap_rows"), st.integers(1, 30), st.integers(1, 30)),
    st.tuples(st.just("random_bytes"), st.integers(0, 2000), st.binary(min_size=1, max_size=20)),
    st.tuples(st.just("meta_replace"), json_values),
    st.tuples(st.just("meta_key"), st.sampled_from(META_KEYS), json_values),
    st.tuples(st.just("meta_drop"), st.sampled_from(META_KEYS)),
    st.tuples(st.just("status_running"),),
)


def _apply(path: Path, mut: tuple) -> None:
    data_p, meta_p = path / "data.csv", path / "meta.json"
    kind = mut[0]
    if kind == "truncate_data":
        raw = data_p.read_bytes()
        data_p.write_bytes(raw[: int(len(raw) * mut[1])])
    elif kind == "truncate_meta":
        raw = meta_p.read_bytes()
        meta_p.write_bytes(raw[: int(len(raw) * mut[1])])
    elif kind in ("cell", "drop_column", "rename_column", "duplicate_row", "swap_rows"):
        lines = data_p.read_bytes().decode("utf-8", "surrogateescape").splitlines()
        table = [line.split(",") for line in lines]
        if kind == "cell" and mut[1] + 1 < len(table) and mut[2] < len(table[mut[1] + 1]):
            table[mut[1] + 1][mut[2]] = mut[3]
        elif kind == "drop_column":
            table = [row[: mut[1]] + row[mut[1] + 1:] for row in table]
        elif kind == "rename_column" and table and mut[1] < len(table[0]):
            table[0][mut[1]] = mut[2]
        elif kind == "duplicate_row" and mut[1] < len(table):
            table.insert(mut[1], list(table[mut[1]]))
        elif kind == "swap_rows" and max(mut[1], mut[2]) < len(table):
            table[mut[1]], table[mut[2]] = table[mut[2]], table[mut[1]]
        text = "".join(",".join(row) + "\n" for row in table)
        data_p.write_bytes(text.encode("utf-8", "surrogateescape"))
    elif kind == "random_bytes":
        raw = bytearray(data_p.read_bytes())
        pos = min(mut[1], len(raw))
        raw[pos:pos + len(mut[2])] = mut[2]
        data_p.write_bytes(bytes(raw))
    elif kind.startswith("meta") or kind == "status_running":
        try:
            meta = json.loads(meta_p.read_bytes())
        except ValueError:
            return
        if kind == "meta_replace":
            meta = mut[1]
        elif isinstance(meta, dict) and kind == "meta_key":
            meta[mut[1]] = mut[2]
        elif isinstance(meta, dict) and kind == "meta_drop":
            meta.pop(mut[1], None)
        elif isinstance(meta, dict) and kind == "status_running":
            meta["status"] = "running"
        meta_p.write_text(json.dumps(meta))


def _fix_checksum(path: Path) -> None:
    try:
        meta = json.loads((path / "meta.json").read_bytes())
        raw = (path / "data.csv").read_bytes()
    except (ValueError, OSError):
        return
    if isinstance(meta, dict):
        meta["data_sha256"] = hashlib.sha256(raw).hexdigest()
        meta["n_rows"] = max(raw.count(b"\n") - 1, 0)
        (path / "meta.json").write_text(json.dumps(meta))


def _check_valid(ds) -> None:
    t = ds.data["t_s"].to_numpy()
    assert np.all(np.diff(t) > 0)
    assert np.isfinite(ds.data.select_dtypes("float").to_numpy()).all()
    assert list(ds.data.columns) == ds.meta["columns"]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    mutations=st.lists(mutation, min_size=1, max_size=3),
    fix=st.booleans(),
    allow_incomplete=st.booleans(),
)
def test_fuzzed_files_raise_only_dataset_error(seed, mutations, fix, allow_incomplete):
    rng = np.random.default_rng(seed)
    n = 30
    frame = {
        "t_s": np.arange(n) * 0.001,
        "flywheel_counts": rng.integers(0, 2**32, n),
        "load_counts": rng.integers(0, 2**32, n),
        "motor_counts": rng.integers(0, 2**32, n),
        "motor_angle_cmd_rad": rng.normal(size=n),
        "ratio_desired": rng.uniform(-3.5, 3.5, n),
        "truth_sphere_angle_rad": rng.uniform(0.3, 1.1, n),
    }
    import pandas as pd

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ds"
        write_dataset(path, pd.DataFrame(frame), experiment="fuzz", parameters={}, encoders=ENC)
        for mut in mutations:
            _apply(path, mut)
        if fix:
            _fix_checksum(path)
        try:
            _check_valid(read_dataset(path, allow_incomplete=allow_incomplete))
        except DatasetError:
            pass
        try:
            recover_dataset(path, force=True)
            _check_valid(read_dataset(path))
        except DatasetError:
            pass


def test_fuzz_mutations_do_reach_the_reader(tmp_path, rng):
    """Guard against a fuzz test that never fails: a known-bad mutation is rejected."""
    import pandas as pd

    n = 5
    frame = pd.DataFrame({"t_s": np.arange(n) * 0.001, "flywheel_counts": np.zeros(n, int),
                          "load_counts": np.zeros(n, int), "motor_counts": np.zeros(n, int)})
    path = tmp_path / "ds"
    write_dataset(path, frame, experiment="fuzz", parameters={}, encoders=ENC)
    _apply(path, ("duplicate_row", 2))
    _fix_checksum(path)
    try:
        read_dataset(path)
    except DatasetError as exc:
        assert "'t_s' repeats" in str(exc)
    else:
        raise AssertionError("a duplicated row was accepted")
