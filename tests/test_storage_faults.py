"""The host's disk fills or refuses: a named error, the rig safe first, the dataset closed ``aborted``.

On a small file system made for the test (a size-limited tmpfs where the test may mount one, else
a fault-injecting ``data.csv`` of the same size, ``tests/small_fs.py``): a CPA run that fills it
mid-run exits non-zero naming the dataset and the rows kept, and the dataset reads back
``aborted`` (no recover step) holding exactly the first rows of the same run on a roomy disk; a
run that cannot fit is refused before the rig moves; a read-only or file target gets a named
error; on the remote backend the target is stopped (safe state) and the host says why. The
writer's own guarantees are tested with injected ENOSPC/EIO/EROFS and on a real tmpfs that fills
up under it (a tmpfs cannot be made read-only while the writer holds its files open: the kernel
refuses the remount, so a file system gone read-only mid-run is the injected EROFS).
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest
from small_fs import DiskUsage, FullDisk, remount, small_filesystem

import dhcvt.datasets.writer as writer_module
from dhcvt.cli import main
from dhcvt.datasets.dataset import read_dataset, read_meta, write_json_atomic
from dhcvt.datasets.errors import DatasetWriteError
from dhcvt.datasets.writer import DatasetWriter

SHORT_CPA = ["--option", "init_time_s=0.4", "--option", "spin_up_start_s=0.6", "--option", "motion_start_s=1.4",
             "--option", "motion_time_s=1.0"]
SEED = 4
COLUMNS = ("t_s", "flywheel_counts", "load_counts", "motor_counts", "motor_angle_cmd_rad", "drive_torque_Nm")
ENCODERS = {"flywheel": (2000, 32), "load": (2000, 32), "motor": (2000, 32)}
#: Room of the small file system for a CPA run: more than the sidecars, far less than the run.
SMALL_KIB = 512


def _rows(rng: np.random.Generator, n: int) -> list[tuple[float, int, int, int, float, float]]:
    counts = rng.integers(0, 2**32, size=(n, 3))
    values = rng.normal(size=(n, 2))
    return [(k * 0.001, *map(int, counts[k]), *map(float, values[k])) for k in range(n)]


def _writer(out: Path) -> DatasetWriter:
    return DatasetWriter(out, COLUMNS, experiment="demo", parameters={}, encoders=ENCODERS).open()


def _hidden_files(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir() if p.name not in ("meta.json", "data.csv"))


@pytest.fixture
def small_disk(tmp_path, monkeypatch):
    """``(directory, mounted)``: a tmpfs of SMALL_KIB KiB, or a stand-in that fails like one."""
    where = tmp_path / "small"
    with small_filesystem(where, SMALL_KIB) as mounted:
        if not mounted:  # not permitted here: the same limit, injected
            monkeypatch.setattr(writer_module, "_open_data_file",
                                lambda path: FullDisk(path, SMALL_KIB * 1024 - 64 * 1024))
            monkeypatch.setattr("dhcvt.datasets.space.shutil.disk_usage",
                                lambda path: DiskUsage(SMALL_KIB * 1024, 0, SMALL_KIB * 1024))
        yield where, mounted


# --- the writer ---------------------------------------------------------------------------------

@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EIO, errno.EROFS], ids=["ENOSPC", "EIO", "EROFS"])
def test_a_failed_write_keeps_every_flushed_row_and_closes_aborted(tmp_path, monkeypatch, rng, code):
    limit = 20_000 + int(rng.integers(0, 5000))  # the failing write is cut part-way through a line
    monkeypatch.setattr(writer_module, "_open_data_file", lambda path: FullDisk(path, limit, code))
    out = tmp_path / "run"
    rows = _rows(rng, 3000)
    w = _writer(out)
    with pytest.raises(DatasetWriteError) as first:
        for row in rows:
            w.append(row)
    kept = first.value.rows_kept
    assert 0 < kept < len(rows)
    with pytest.raises(DatasetWriteError) as final:
        w.close("aborted", "error: the write failed")
    message = str(final.value)
    assert message.startswith(f"{out / 'data.csv'}: ") and f"({errno.errorcode[code]})" in message
    assert f"kept {kept} rows" in message and "closed 'aborted'" in message
    assert "Errno" not in message and os.strerror(code) not in message  # named, not the OS's text
    ds = read_dataset(out)  # no recover step, checksum and row count right
    assert ds.status == "aborted" and errno.errorcode[code] in ds.reason
    assert len(ds.data) == kept
    expected = np.array(rows[:kept], dtype=float)
    np.testing.assert_array_equal(ds.data[list(COLUMNS[:4])].to_numpy(float), expected[:, :4])
    np.testing.assert_allclose(ds.data[list(COLUMNS[4:])].to_numpy(), expected[:, 4:], rtol=5e-12)
    assert _hidden_files(out) == []  # no temporary file, the reserve became meta.json


def test_a_dataset_that_cannot_be_closed_names_the_recover_command(tmp_path, monkeypatch, rng, capsys):
    monkeypatch.setattr(writer_module, "_open_data_file", lambda path: FullDisk(path, 40_000, errno.EROFS))
    out = tmp_path / "run"
    w = _writer(out)
    with pytest.raises(DatasetWriteError):
        for row in _rows(rng, 2000):
            w.append(row)

    def read_only(src: object, dst: object) -> None:
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(os, "replace", read_only)  # neither the reserve nor a new file can be put in place
    with pytest.raises(DatasetWriteError) as final:
        w.close("aborted", "error: the write failed")
    monkeypatch.undo()
    message = str(final.value)
    assert f"`dhcvt datasets recover {out}`" in message and "still says 'running'" in message
    assert read_meta(out)["status"] == "running"
    assert main(["datasets", "recover", "--force", str(out)]) == 0  # the writer is this test process
    ds = read_dataset(out)
    assert ds.status == "aborted" and len(ds.data) == final.value.rows_kept > 0
    assert _hidden_files(out) == []


def test_closing_on_a_full_tmpfs_needs_no_free_space(tmp_path, rng):
    where = tmp_path / "tiny"
    with small_filesystem(where, 128) as mounted:
        if not mounted:
            pytest.skip("mounting a tmpfs is not permitted here (the injected faults are tested above)")
        out = where / "run"
        w = _writer(out)
        rows = _rows(rng, 20000)
        with pytest.raises(DatasetWriteError) as first:
            for row in rows:
                w.append(row)
        assert first.value.errno == errno.ENOSPC
        with pytest.raises(OSError) as no_room:  # the disk is full: a new meta.json could not be written
            write_json_atomic(where / "probe.json", {"status": "aborted", "padding": "x" * 8192})
        assert no_room.value.errno == errno.ENOSPC
        with pytest.raises(DatasetWriteError, match="closed 'aborted'"):
            w.close("aborted", "error: disk full")
        ds = read_dataset(out)
        assert ds.status == "aborted" and len(ds.data) == first.value.rows_kept > 0
        np.testing.assert_array_equal(ds.data["t_s"].to_numpy(), [r[0] for r in rows[:len(ds.data)]])
        assert sorted(p.name for p in where.iterdir()) == ["run"]  # the probe left nothing behind


# --- the commands -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def roomy_cpa(tmp_path_factory):
    """The same CPA run on a disk with room: what the small one must hold the beginning of."""
    out = tmp_path_factory.mktemp("roomy") / "cpa"
    assert main(["acquire", "cpa", "--backend", "sim", "--seed", str(SEED), "--out", str(out), "--quiet",
                 *SHORT_CPA]) == 0
    return read_dataset(out)


@pytest.mark.slow
def test_cpa_on_a_file_system_that_fills_mid_run(small_disk, roomy_cpa, capsys):
    where, _ = small_disk
    out = where / "cpa"
    code = main(["acquire", "cpa", "--backend", "sim", "--seed", str(SEED), "--out", str(out), "--quiet", "--force",
                 *SHORT_CPA])
    err = capsys.readouterr().err.strip()
    assert code == 1 and len(err.splitlines()) == 1
    ds = read_dataset(out)  # closed by the run itself: no recover step
    n = len(ds.data)
    assert ds.status == "aborted" and 0 < n < len(roomy_cpa.data)
    assert str(out / "data.csv") in err and f"kept {n} rows" in err and "(ENOSPC)" in err
    assert "safe state first" in err and "Errno" not in err
    assert ds.data.equals(roomy_cpa.data.iloc[:n])  # every flushed row, as the roomy disk has it


def test_a_run_that_cannot_fit_is_refused_before_the_rig_moves(tmp_path, small_disk, monkeypatch, capsys):
    where, _ = small_disk
    started = []
    monkeypatch.setattr("dhcvt.acquisition.run_loop.run_plan", lambda *a, **k: started.append(a))
    code = main(["acquire", "cpa", "--backend", "sim", "--out", str(where / "cpa"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and started == [] and not (where / "cpa").exists()
    assert len(err.splitlines()) == 1 and "InsufficientSpaceError" in err and str(where / "cpa") in err
    assert "--force" in err and "free" in err

    comp = Path(__file__).parent / "golden" / "compensator_v1_pi.json"
    code = main(["validate", "--backend", "sim", "--compensator", str(comp), "--out", str(where / "val"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and started == [] and "validation datasets" in err and "--force" in err


def test_a_read_only_or_file_target_gets_a_named_error(tmp_path, monkeypatch, capsys):
    where = tmp_path / "ro"
    with small_filesystem(where, 256) as mounted:
        if mounted:
            remount(where, "ro")
        else:
            def refuse(self: Path, *args: object, **kwargs: object) -> None:
                raise OSError(errno.EROFS, "Read-only file system", str(self))

            monkeypatch.setattr(Path, "mkdir", refuse)
        code = main(["acquire", "cpa", "--backend", "sim", "--out", str(where / "run"), "--quiet", "--force"])
        err = capsys.readouterr().err.strip()
        if mounted:
            remount(where, "rw")
    monkeypatch.undo()
    assert code == 1 and len(err.splitlines()) == 1
    assert f"{where / 'run'}: the file system is read-only (EROFS) while creating the dataset directory" in err
    assert "Errno" not in err

    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory\n")
    for target in (blocker, blocker / "run"):
        code = main(["acquire", "cpa", "--backend", "sim", "--out", str(target), "--quiet", "--force"])
        err = capsys.readouterr().err.strip()
        assert code == 1 and f"{target}: " in err and "not a directory" in err and "Errno" not in err


@pytest.mark.slow
def test_remote_write_failure_stops_the_target_and_says_why(small_disk, monkeypatch, capsys):
    from dhcvt.acquisition.remote.sim_serve import sim_target_server

    where, _ = small_disk
    out = where / "cpa"
    server = sim_target_server(seed=SEED, realtime=True).start()  # a silent host would trip its underrun
    at_close = []
    close = DatasetWriter.close

    def close_and_look(self: DatasetWriter, *args: object, **kwargs: object) -> object:
        at_close.append(server.status()["state"])  # the target's state when the dataset is closed
        return close(self, *args, **kwargs)

    monkeypatch.setattr(DatasetWriter, "close", close_and_look)
    try:
        code = main(["acquire", "cpa", "--backend", "remote", "--address", server.address_text, "--out", str(out),
                     "--quiet", "--force", *SHORT_CPA])
        err = capsys.readouterr().err.strip()
        status = server.status()
    finally:
        server.stop()
    ds = read_dataset(out)
    n = len(ds.data)
    assert code == 1 and ds.status == "aborted" and 0 < n < 2401
    assert f"kept {n} rows" in err and "the target was put in its safe state first" in err
    assert "the host stopped streaming: it could not write the dataset" in err
    assert at_close == ["done"]  # stopped (safe state) before the dataset was closed
    # The target stopped on the host's STOP, well before the plan's end: no underrun, no fault.
    stats = status["stats"]
    assert stats["faults"] == 0 and stats["underrun_periods"] == 0 and status["fault_log"] == []
    assert n <= stats["periods_executed"] < 2401


@pytest.fixture(scope="module")
def short_sweep(sim_dataset):
    """A short sweep dataset for the calibration, recorded before any small disk exists."""
    return sim_dataset("sweep", seed=4, truth=(), ratio_min=-1.0, ratio_max=1.0, rate_per_s=1.0, settle_s=0.5)


def test_robustness_and_calibrate_are_refused_before_any_run(tmp_path, short_sweep, small_disk, monkeypatch,
                                                             capsys):
    where, _ = small_disk
    ran = []
    monkeypatch.setattr("dhcvt.validation.robustness._local_results", lambda *a, **k: ran.append(a) or [])
    comp = Path(__file__).parent / "golden" / "compensator_v1_pi.json"
    code = main(["robustness", str(comp), "--rig", "as-built", "--vary", "reconfiguration.gearbox_backlash_rad=±10%",
                 "--n", "2", "--keep-datasets", "--quick", "--out", str(where / "study")])
    err = capsys.readouterr().err.strip()
    assert code == 1 and ran == [] and "InsufficientSpaceError" in err and "--force" in err

    sweep = short_sweep
    friction = tmp_path / "friction.json"
    friction.write_text(json.dumps({
        "format": "dhcvt-friction",
        "input": {"coulomb_torque_Nm": 0.41, "viscous_Nm_s_per_rad": 0.005},
        "output": {"coulomb_torque_Nm": 0.2, "viscous_Nm_s_per_rad": 0.001},
    }))
    monkeypatch.setattr("tempfile.tempdir", str(where))  # the replays' scratch directory is the small disk
    code = main(["calibrate", "--rig", "as-built", str(friction), str(sweep), "--out", str(tmp_path / "rig.toml"),
                 "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and "largest replayed dataset" in err and "--force" in err
    assert [p.name for p in where.iterdir()] == ["study"]  # no replay was started there
    assert not (tmp_path / "rig.toml").exists()
