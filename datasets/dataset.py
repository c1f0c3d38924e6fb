"""The dhcvt dataset format (version 1) and its validating reader.

A dataset is one directory holding two files (the full specification is ``datasets/FORMAT.md``):

``data.csv``
    The samples, one row per control period. The header names the columns; ``t_s`` comes first,
    then the raw encoder counters ``flywheel_counts``, ``load_counts``, ``motor_counts``
    (unsigned integers that wrap modulo ``2**counter_bits``), then the plan's command channels,
    then the simulator's ``truth_*`` channels. Every other column carries a unit suffix
    (:data:`UNIT_SUFFIXES`) or is dimensionless by name (:data:`DIMENSIONLESS_TOKENS`).
``meta.json``
    Format version, experiment name and parameters, the column list, each encoder's
    ``counts_per_rev`` and ``counter_bits``, rig backend and parameters, seed, software
    provenance, start time, ``status`` (``running``, ``complete`` or ``aborted``), reason, row
    count and the SHA-256 of ``data.csv``.

This module owns the format: the streaming writer of :mod:`acquisition.dataset_writer` imports
its constants and helpers, and identification reads datasets through :func:`read_dataset`
without importing anything from ``acquisition``.

Examples
--------
>>> import pandas as pd, tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp()) / "run"
>>> frame = pd.DataFrame({"t_s": [0.0, 0.001], "flywheel_counts": [0, 3],
...                       "load_counts": [0, 1], "motor_counts": [0, 0],
...                       "truth_sphere_angle_rad": [0.87, 0.87]})
>>> meta = write_dataset(d, frame, experiment="example", parameters={},
...                      encoders={"flywheel": (2000, 32), "load": (2000, 32), "motor": (2000, 32)})
>>> ds = read_dataset(d)
>>> ds.status, ds.counts_per_rev("load"), list(ds.without_truth().data.columns)
('complete', 2000, ['t_s', 'flywheel_counts', 'load_counts', 'motor_counts'])
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import datetime as _dt
import functools
import hashlib
import io
import json
import math
import os
import re
import socket
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dhcvt.datasets.errors import DatasetError
from dhcvt.datasets.storage import make_directory, recover_hint, storage_error

# --------------------------------------------------------------------------------------------
# Format constants (shared with acquisition.dataset_writer)
# --------------------------------------------------------------------------------------------

FORMAT_NAME = "dhcvt-dataset"
FORMAT_VERSION = 1
DATA_FILE = "data.csv"
META_FILE = "meta.json"
TIME_COLUMN = "t_s"
ENCODER_NAMES = ("flywheel", "load", "motor")
COUNT_SUFFIX = "_counts"
COUNT_COLUMNS = tuple(f"{name}{COUNT_SUFFIX}" for name in ENCODER_NAMES)
TRUTH_PREFIX = "truth_"

#: The streaming writer's pre-allocated room for the final ``meta.json`` (``datasets/FORMAT.md``).
META_RESERVE_FILE = ".meta.json.reserve"
STATUS_RUNNING = "running"
STATUS_COMPLETE = "complete"
STATUS_ABORTED = "aborted"
STATUSES = (STATUS_RUNNING, STATUS_COMPLETE, STATUS_ABORTED)

#: Unit suffixes a column name may end with, and the SI unit each stands for. Matching takes
#: the longest suffix, so ``_rad_per_s2`` is an angular acceleration, not an angle.
UNIT_SUFFIXES: Mapping[str, str] = {
    "_s": "s",
    "_Hz": "1/s",
    "_rad": "rad",
    "_deg": "degree",
    "_rad_per_s": "rad/s",
    "_rad_per_s2": "rad/s^2",
    "_m": "m",
    "_m_per_s": "m/s",
    "_m_per_s2": "m/s^2",
    "_N": "N",
    "_Nm": "N·m",
    "_N_per_m": "N/m",
    "_Nm_per_rad": "N·m/rad",
    "_Nms_per_rad": "N·m·s/rad",
    "_Nm_s_per_rad": "N·m·s/rad",
    "_kg": "kg",
    "_kg_m2": "kg·m^2",
    "_A": "A",
    "_V": "V",
    "_W": "W",
    "_J": "J",
    "_1": "dimensionless",
    COUNT_SUFFIX: "encoder counts (integer)",
}

#: Underscore-separated words that mark a column as dimensionless when it has no unit suffix,
#: e.g. ``ratio_desired``, ``truth_ratio``, ``phase_index``, ``compensator_enabled_flag``.
DIMENSIONLESS_TOKENS = ("ratio", "index", "flag", "phase", "fraction", "dimensionless")

#: Keys every ``meta.json`` must hold, whatever its status.
REQUIRED_META_KEYS = (
    "format",
    "format_version",
    "experiment",
    "columns",
    "encoders",
    "rig",
    "software",
    "start_time_utc",
    "status",
)

_SHA256_RE = re.compile(r"^[0-9a-f]{64}$")


def column_unit(name: str) -> str | None:
    """The unit a column name declares, or ``None`` if it declares none.

    Parameters
    ----------
    name : str
        Column name, with or without the ``truth_`` prefix.

    Returns
    -------
    str or None
        The SI unit of the longest matching suffix in :data:`UNIT_SUFFIXES`, ``'dimensionless'``
        for names holding one of :data:`DIMENSIONLESS_TOKENS`, otherwise ``None``.

    Examples
    --------
    >>> column_unit("flywheel_velocity_rad_per_s"), column_unit("ratio_desired"), column_unit("speed")
    ('rad/s', 'dimensionless', None)
    """
    for suffix in sorted(UNIT_SUFFIXES, key=len, reverse=True):
        if name.endswith(suffix) and len(name) > len(suffix):
            return UNIT_SUFFIXES[suffix]
    tokens = name.split("_")
    if any(token in DIMENSIONLESS_TOKENS for token in tokens):
        return "dimensionless"
    return None


def validate_columns(columns: Sequence[str], *, where: str = DATA_FILE) -> None:
    """Check a column list against the format; raise :class:`DatasetError` if it breaks it.

    Rules: ``t_s`` first and at least one channel after it; names unique, made of letters,
    digits and underscores; a ``_counts`` column is one of the encoder counters
    (:data:`COUNT_COLUMNS`, each optional: a log carries the encoders it has); every other
    column declares a unit (:func:`column_unit`).
    """
    columns = list(columns)
    if not columns or columns[0] != TIME_COLUMN:
        first = columns[0] if columns else None
        raise DatasetError(f"{where}: first column is {first!r}; expected {TIME_COLUMN!r}")
    seen: set[str] = set()
    for name in columns:
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
            raise DatasetError(
                f"{where}: column name {name!r} is not an identifier (letters, digits, '_')"
            )
        if name in seen:
            raise DatasetError(f"{where}: column {name!r} appears more than once")
        seen.add(name)
    if len(columns) < 2:
        raise DatasetError(
            f"{where}: only the column {TIME_COLUMN!r}; expected at least one channel (a counter "
            f"{list(COUNT_COLUMNS)}, a speed, a torque, ...)"
        )
    for name in columns[1:]:
        if name in COUNT_COLUMNS:
            continue
        if name.endswith(COUNT_SUFFIX):
            raise DatasetError(
                f"{where}: column {name!r} ends in {COUNT_SUFFIX!r} but is not one of the encoder "
                f"counters {list(COUNT_COLUMNS)}"
            )
        if column_unit(name) is None:
            raise DatasetError(
                f"{where}: column {name!r} carries no unit; expected a suffix from "
                f"{sorted(UNIT_SUFFIXES)} or a dimensionless word {list(DIMENSIONLESS_TOKENS)} "
                "(see datasets/FORMAT.md)"
            )


#: Significant digits of float cells other than ``t_s``: relative error ≤ 5e-13, far below any
#: sensor resolution, and about three times faster to write than the shortest exact repr.
FLOAT_DIGITS = 12


def row_template(columns: Sequence[str]) -> str:
    """The ``%``-format template of one CSV line for ``columns`` (with its ``\\n``).

    ``t_s`` as ``%s`` (Python's and numpy's shortest text that reads back to the identical
    float), counters as ``%d``, every other column as ``%.12g``. Use as
    ``row_template(columns) % tuple(values)``.

    >>> row_template(["t_s", "motor_counts", "torque_Nm"]) % (0.001, 42, 1 / 3)
    '0.001,42,0.333333333333\\n'
    """
    return ",".join(cell_format(name) for name in columns) + "\n"


def cell_format(column: str) -> str:
    """The ``%`` conversion of one column's cells: ``%s`` for ``t_s``, ``%d`` for counters, else ``%.12g``.

    >>> [cell_format(c) for c in ("t_s", "motor_counts", "torque_Nm")]
    ['%s', '%d', '%.12g']
    """
    if column == TIME_COLUMN:
        return "%s"
    if column.endswith(COUNT_SUFFIX):
        return "%d"
    return f"%.{FLOAT_DIGITS}g"


def header_line(columns: Sequence[str]) -> str:
    """The CSV header line (with its ``\\n``)."""
    return ",".join(columns) + "\n"


def canonical_json(obj: Any) -> str:
    """Canonical JSON (sorted keys, no spaces) used for parameter hashes."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, default=str)


def parameter_hash(parameters: Mapping[str, Any] | None) -> str | None:
    """SHA-256 (hex) of the canonical JSON of a parameter dictionary, ``None`` for ``None``."""
    if parameters is None:
        return None
    return hashlib.sha256(canonical_json(parameters).encode("utf-8")).hexdigest()


def utc_now_iso() -> str:
    """Current UTC time as an ISO-8601 string with a ``Z`` suffix (ms resolution)."""
    now = _dt.datetime.now(_dt.UTC)
    return now.strftime("%Y-%m-%dT%H:%M:%S.") + f"{now.microsecond // 1000:03d}Z"


def json_text(obj: Any) -> str:
    """The text of a ``meta.json`` document (indented, no NaN, a final newline)."""
    return json.dumps(obj, indent=2, sort_keys=False, allow_nan=False, default=str) + "\n"


def write_json_atomic(path: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` atomically: temporary file, fsync, ``os.replace``.

    A reader sees either the old file or the new one, never a half-written one (POSIX rename
    semantics). If writing the temporary file fails (a full disk, say), it is removed and the
    ``OSError`` propagates; ``path`` is unchanged.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    text = json_text(obj)
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_directory(path.parent)


def write_closing_meta(directory: str | os.PathLike[str], meta: Mapping[str, Any]) -> None:
    """The closing ``meta.json``: written in place into the writer's reserve, renamed over ``meta.json``.

    The reserve's (``META_RESERVE_FILE``) bytes were allocated when the writer opened, so on a
    full disk overwriting them needs no new space, and the rename is atomic. Without a (large
    enough) reserve, or if writing into it fails, :func:`write_json_atomic` (a new temporary
    file) is the fallback, and the reserve is removed.

    Raises
    ------
    OSError
        Neither way worked; ``meta.json`` is unchanged.
    """
    directory = Path(directory)
    meta_path, reserve = directory / META_FILE, directory / META_RESERVE_FILE
    data = json_text(meta).encode("utf-8")
    try:
        with open(reserve, "r+b") as fh:
            fits = len(data) <= os.fstat(fh.fileno()).st_size
            if fits:
                fh.write(data)
                fh.truncate(len(data))
                fh.flush()
                os.fsync(fh.fileno())
        if fits:
            os.replace(reserve, meta_path)
            fsync_directory(directory)
            return
    except OSError:
        pass  # no reserve, or it failed: a new temporary file may still work
    write_json_atomic(meta_path, meta)
    with contextlib.suppress(OSError):
        reserve.unlink()


def fsync_directory(directory: str | os.PathLike[str]) -> None:
    """Make a rename in ``directory`` durable where the platform allows it (never raises)."""
    try:
        dir_fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dir_fd)
    except OSError:
        pass
    finally:
        os.close(dir_fd)


def encoders_meta(encoders: Mapping[str, Any]) -> dict[str, dict[str, int]]:
    """The ``encoders`` block of ``meta.json`` from specs or ``(counts_per_rev, counter_bits)``.

    Accepts objects with ``counts_per_rev``/``counter_bits`` attributes (``EncoderSpec``),
    mappings with those keys, or 2-tuples.
    """
    out: dict[str, dict[str, int]] = {}
    for name, spec in encoders.items():
        if isinstance(spec, Mapping):
            cpr, bits = spec["counts_per_rev"], spec.get("counter_bits", 32)
        elif isinstance(spec, tuple):
            cpr, bits = spec
        else:
            cpr, bits = spec.counts_per_rev, spec.counter_bits
        out[str(name)] = {"counts_per_rev": int(cpr), "counter_bits": int(bits)}
    return out


def new_meta(
    *,
    columns: Sequence[str],
    experiment: str,
    parameters: Mapping[str, Any],
    encoders: Mapping[str, Any],
    backend: str,
    rig_description: Mapping[str, Any] | None = None,
    rig_parameters: Mapping[str, Any] | None = None,
    rig_parameter_hash: str | None = None,
    seed: int | None = None,
    control_period_s: float | None = None,
    software: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A ``meta.json`` document with status ``running`` (the writer's starting point).

    ``rig_parameter_hash`` defaults to :func:`parameter_hash` of ``rig_parameters``; pass the
    rig's own (``RigParams.parameter_hash()``) so datasets and parameter files agree.
    """
    if software is None:
        software = software_provenance()
    meta: dict[str, Any] = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "experiment": {"name": str(experiment), "parameters": dict(parameters)},
        "columns": list(columns),
        "encoders": encoders_meta(encoders),
        "rig": {
            "backend": str(backend),
            "description": dict(rig_description) if rig_description is not None else {},
            "parameters": dict(rig_parameters) if rig_parameters is not None else None,
            "parameter_hash": rig_parameter_hash if rig_parameter_hash is not None else parameter_hash(rig_parameters),
        },
        "seed": seed,
        "control_period_s": control_period_s,
        "software": dict(software),
        "start_time_utc": utc_now_iso(),
        "end_time_utc": None,
        "writer": {"pid": os.getpid(), "host": socket.gethostname()},
        "status": STATUS_RUNNING,
        "reason": None,
        "n_rows": None,
        "data_sha256": None,
    }
    if extra:
        meta.update(extra)
    return meta


def software_provenance() -> dict[str, Any]:
    """Name, version, git commit and dirty flag of the running dhcvt code.

    The git fields are ``None`` when the code is not in a git work tree or git is missing. They
    are read once per process (two ``git`` child processes; the code a process runs is the code
    it loaded), and a forked worker process inherits them.
    """
    version = None
    try:
        from importlib.metadata import version as _version

        version = _version("dhcvt")
    except Exception:  # noqa: BLE001 - not installed: fall back to None
        version = None
    commit, dirty = _git_state(str(Path(__file__).resolve().parent.parent))
    return {"name": "dhcvt", "version": version, "git_commit": commit, "git_dirty": dirty}


@functools.cache
def _git_state(root: str) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the git work tree at ``root``, or (None, None)."""
    import subprocess

    commit: str | None = None
    dirty: bool | None = None
    try:
        res = subprocess.run(
            ["git", "-C", root, "rev-parse", "HEAD"],
            capture_output=True, text=True, timeout=5, check=False,
        )
        if res.returncode == 0:
            commit = res.stdout.strip() or None
            res = subprocess.run(
                ["git", "-C", root, "status", "--porcelain", "--untracked-files=no"],
                capture_output=True, text=True, timeout=5, check=False,
            )
            if res.returncode == 0:
                dirty = bool(res.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    return commit, dirty


def write_dataset(
    path: str | os.PathLike[str],
    data: pd.DataFrame,
    *,
    experiment: str,
    parameters: Mapping[str, Any],
    encoders: Mapping[str, Any],
    backend: str = "import",
    status: str = STATUS_COMPLETE,
    reason: str | None = None,
    extra: Mapping[str, Any] | None = None,
    **meta_options: Any,
) -> dict[str, Any]:
    """Write a whole table as a closed dataset (non-streaming; used by imports and tests).

    Parameters
    ----------
    path : path-like
        Dataset directory; created, must not already hold a dataset.
    data : pandas.DataFrame
        Columns as the format requires (see :func:`validate_columns`); count columns integer.
    experiment, parameters, encoders, backend, status, reason, extra, **meta_options
        As in :func:`new_meta`; ``status`` is ``'complete'`` or ``'aborted'``.

    Returns
    -------
    dict
        The ``meta.json`` document written.
    """
    if status not in (STATUS_COMPLETE, STATUS_ABORTED):
        raise DatasetError(f"write_dataset: status {status!r}; expected 'complete' or 'aborted'")
    path = Path(path)
    columns = [str(c) for c in data.columns]
    validate_columns(columns, where=str(path / DATA_FILE))
    _prepare_directory(path)
    meta = new_meta(
        columns=columns, experiment=experiment, parameters=parameters, encoders=encoders,
        backend=backend, extra=extra, **meta_options,
    )
    buf = io.StringIO()
    buf.write(header_line(columns))
    template = row_template(columns)
    cols = [data[c].to_numpy() for c in columns]
    for row in zip(*cols, strict=True):
        buf.write(template % row)
    raw = buf.getvalue().encode("utf-8")
    meta.update(
        status=status,
        reason=reason,
        end_time_utc=utc_now_iso(),
        n_rows=int(len(data)),
        data_sha256=hashlib.sha256(raw).hexdigest(),
    )
    target = path / DATA_FILE
    try:
        with open(target, "wb") as fh:
            fh.write(raw)
        target = path / META_FILE
        write_json_atomic(target, meta)
    except OSError as exc:
        with contextlib.suppress(OSError):  # no data.csv without its meta.json
            (path / DATA_FILE).unlink()
        raise storage_error(exc, target, writing=f"writing the dataset ({len(data)} rows)",
                            kept="nothing was kept") from None
    return meta


def _prepare_directory(path: Path) -> None:
    if path.exists() and not path.is_dir():
        raise FileExistsError(f"{path}: exists and is not a directory; expected a new dataset directory")
    if (path / META_FILE).exists() or (path / DATA_FILE).exists():
        raise FileExistsError(f"{path}: already holds a dataset; choose a new output directory")
    make_directory(path, what="the dataset directory")


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Dataset:
    """A validated dataset in memory.

    Attributes
    ----------
    path : pathlib.Path
        The dataset directory.
    meta : dict
        The ``meta.json`` document (a private copy).
    data : pandas.DataFrame
        The samples; ``t_s`` strictly increasing, count columns integer, all values finite.
    """

    path: Path
    meta: dict[str, Any]
    data: pd.DataFrame

    @property
    def status(self) -> str:
        """``'complete'`` or ``'aborted'`` (``'running'`` never reaches a reader unrecovered)."""
        return str(self.meta["status"])

    @property
    def reason(self) -> str | None:
        """Why the run ended (``None`` for a normal completion)."""
        return self.meta.get("reason")

    @property
    def experiment(self) -> str:
        """Experiment (plan) name."""
        return str(self.meta["experiment"]["name"])

    @property
    def parameters(self) -> dict[str, Any]:
        """The experiment's parameters as recorded."""
        return dict(self.meta["experiment"]["parameters"])

    @property
    def rig_parameters(self) -> dict[str, Any] | None:
        """The full rig parameters (``RigParams.to_dict()``), if recorded."""
        params = self.meta["rig"].get("parameters")
        return copy.deepcopy(params) if params is not None else None

    @property
    def control_period_s(self) -> float | None:
        """Control period in s, if recorded."""
        value = self.meta.get("control_period_s")
        return None if value is None else float(value)

    @property
    def truth_columns(self) -> tuple[str, ...]:
        """Columns only a simulator can record (prefix ``truth_``)."""
        return tuple(c for c in self.data.columns if c.startswith(TRUTH_PREFIX))

    def _encoder(self, encoder_name: str) -> Mapping[str, Any]:
        encoders = self.meta["encoders"]
        if encoder_name not in encoders:
            raise DatasetError(
                f"{self.path / META_FILE}: encoder {encoder_name!r} not in 'encoders'; expected one "
                f"of {sorted(encoders)}"
            )
        return encoders[encoder_name]

    def counts_per_rev(self, encoder_name: str) -> int:
        """Counts per revolution of encoder ``'flywheel'``, ``'load'`` or ``'motor'``."""
        return int(self._encoder(encoder_name)["counts_per_rev"])

    def counter_bits(self, encoder_name: str) -> int:
        """Width in bits of the counter of an encoder (counts wrap modulo ``2**bits``)."""
        return int(self._encoder(encoder_name)["counter_bits"])

    def without_truth(self) -> Dataset:
        """The same dataset without any ``truth_*`` column (what identification may see)."""
        keep = [c for c in self.data.columns if not c.startswith(TRUTH_PREFIX)]
        meta = copy.deepcopy(self.meta)
        meta["columns"] = keep
        meta["truth_removed"] = True
        return dataclasses.replace(self, meta=meta, data=self.data[keep].copy())

    def __repr__(self) -> str:
        return (
            f"Dataset(path={str(self.path)!r}, experiment={self.experiment!r}, "
            f"status={self.status!r}, rows={len(self.data)}, columns={list(self.data.columns)})"
        )


def read_meta(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and validate ``meta.json`` of a dataset directory (not the data).

    Raises
    ------
    DatasetError
        If the file is missing, is not JSON, or a key is missing or malformed.
    """
    path = Path(path)
    meta_path = path / META_FILE
    if not path.is_dir():
        raise DatasetError(f"{path}: not a directory; expected a dataset directory with {META_FILE} and {DATA_FILE}")
    try:
        raw = meta_path.read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"{meta_path}: file missing; expected the dataset metadata") from None
    except OSError as exc:
        raise DatasetError(f"{meta_path}: cannot be read ({exc})") from None
    try:
        meta = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise DatasetError(f"{meta_path}: not valid JSON ({exc})") from None
    _validate_meta(meta, meta_path)
    return meta


def _validate_meta(meta: Any, where: Path) -> None:
    def bad(key: str, expected: str, got: Any) -> DatasetError:
        text = repr(got)
        if len(text) > 80:
            text = text[:77] + "..."
        return DatasetError(f"{where}: key {key!r} is {text}; expected {expected}")

    if not isinstance(meta, dict):
        raise DatasetError(f"{where}: top level is {type(meta).__name__}; expected a JSON object")
    for key in REQUIRED_META_KEYS:
        if key not in meta:
            raise DatasetError(f"{where}: key {key!r} missing; expected keys {list(REQUIRED_META_KEYS)}")
    if meta["format"] != FORMAT_NAME:
        raise bad("format", repr(FORMAT_NAME), meta["format"])
    version = meta["format_version"]
    if not isinstance(version, int) or isinstance(version, bool) or version != FORMAT_VERSION:
        raise bad("format_version", f"{FORMAT_VERSION} (the version this reader knows)", version)
    exp = meta["experiment"]
    if not isinstance(exp, dict):
        raise bad("experiment", "an object with 'name' and 'parameters'", exp)
    if not isinstance(exp.get("name"), str) or not exp.get("name"):
        raise bad("experiment.name", "a non-empty string", exp.get("name"))
    if not isinstance(exp.get("parameters"), dict):
        raise bad("experiment.parameters", "an object", exp.get("parameters"))
    columns = meta["columns"]
    if not isinstance(columns, list) or not all(isinstance(c, str) for c in columns):
        raise bad("columns", "a list of column names", columns)
    validate_columns(columns, where=f"{where}: key 'columns'")
    encoders = meta["encoders"]
    if not isinstance(encoders, dict):
        raise bad("encoders", "an object keyed by encoder name", encoders)
    for name in ENCODER_NAMES:
        if f"{name}{COUNT_SUFFIX}" not in columns and name not in encoders:
            continue  # a log without this encoder
        spec = encoders.get(name)
        if not isinstance(spec, dict):
            raise bad(f"encoders.{name}", "an object with 'counts_per_rev' and 'counter_bits'", spec)
        cpr = spec.get("counts_per_rev")
        if not isinstance(cpr, int) or isinstance(cpr, bool) or cpr <= 0:
            raise bad(f"encoders.{name}.counts_per_rev", "a positive integer", cpr)
        bits = spec.get("counter_bits")
        if not isinstance(bits, int) or isinstance(bits, bool) or not 8 <= bits <= 64:
            raise bad(f"encoders.{name}.counter_bits", "an integer in [8, 64]", bits)
    rig = meta["rig"]
    if not isinstance(rig, dict) or not isinstance(rig.get("backend"), str):
        raise bad("rig", "an object with a string 'backend'", rig)
    if rig.get("parameters") is not None and not isinstance(rig.get("parameters"), dict):
        raise bad("rig.parameters", "an object or null", rig.get("parameters"))
    if not isinstance(meta["software"], dict):
        raise bad("software", "an object", meta["software"])
    if not isinstance(meta["start_time_utc"], str):
        raise bad("start_time_utc", "an ISO-8601 string", meta["start_time_utc"])
    status = meta["status"]
    if status not in STATUSES:
        raise bad("status", f"one of {list(STATUSES)}", status)
    reason = meta.get("reason")
    if reason is not None and not isinstance(reason, str):
        raise bad("reason", "a string or null", reason)
    period = meta.get("control_period_s")
    if period is not None and not (
        isinstance(period, (int, float)) and not isinstance(period, bool) and math.isfinite(period) and period > 0
    ):
        raise bad("control_period_s", "a positive number or null", period)
    if status != STATUS_RUNNING:
        n_rows = meta.get("n_rows")
        if not isinstance(n_rows, int) or isinstance(n_rows, bool) or n_rows < 0:
            raise bad("n_rows", f"a non-negative integer (status {status!r})", n_rows)
        digest = meta.get("data_sha256")
        if not isinstance(digest, str) or not _SHA256_RE.match(digest):
            raise bad("data_sha256", f"64 lower-case hex digits (status {status!r})", digest)


def _complete_lines(raw: bytes) -> bytes:
    """``raw`` cut after its last newline (drops a partial line left by a killed writer)."""
    end = raw.rfind(b"\n")
    return raw[: end + 1] if end >= 0 else b""


def read_dataset(path: str | os.PathLike[str], *, allow_incomplete: bool = False) -> Dataset:
    """Read and validate a dataset directory.

    Parameters
    ----------
    path : path-like
        Dataset directory holding ``meta.json`` and ``data.csv``.
    allow_incomplete : bool
        Accept a dataset whose status is still ``running`` (its writer was killed). The
        returned dataset holds every complete row (a partial last line is dropped) and reads
        as status ``'aborted'`` with a reason saying so; the files on disk are not changed
        (:func:`recover_dataset` does that).

    Returns
    -------
    Dataset

    Raises
    ------
    DatasetError
        For anything that breaks the format: missing file, bad metadata key, columns that do
        not match ``meta.json`` or carry no unit, non-numeric or non-finite values, time not
        strictly increasing, counts outside ``[0, 2**counter_bits)``, a checksum or row count
        that does not match. The message names the file, column or key.
    """
    path = Path(path)
    meta = read_meta(path)
    data_path = path / DATA_FILE
    try:
        raw = data_path.read_bytes()
    except FileNotFoundError:
        if meta["status"] == STATUS_RUNNING and allow_incomplete:
            raw = b""
        else:
            raise DatasetError(f"{data_path}: file missing; expected the dataset samples") from None
    except OSError as exc:
        raise DatasetError(f"{data_path}: cannot be read ({exc})") from None

    incomplete = meta["status"] == STATUS_RUNNING
    if incomplete:
        if not allow_incomplete:
            raise DatasetError(
                f"{path / META_FILE}: key 'status' is 'running': the run did not finish (or is still "
                "going); expected 'complete' or 'aborted'. Read it with allow_incomplete=True or run "
                f"'dhcvt datasets recover {path}'"
            )
        raw = _complete_lines(raw)
        if not raw:
            raw = header_line(meta["columns"]).encode("utf-8")
        meta = copy.deepcopy(meta)
        meta["status"] = STATUS_ABORTED
        meta["reason"] = "incomplete: the writer did not finish (status was 'running'); read without recovery"
    else:
        digest = hashlib.sha256(raw).hexdigest()
        if digest != meta["data_sha256"]:
            raise DatasetError(
                f"{data_path}: SHA-256 is {digest}; expected {meta['data_sha256']} from "
                f"{META_FILE} key 'data_sha256' (file changed or truncated after the run)"
            )
    data = _parse_data(raw, meta, data_path)
    if incomplete:
        meta["n_rows"] = int(len(data))
    elif len(data) != meta["n_rows"]:
        raise DatasetError(
            f"{data_path}: holds {len(data)} rows; expected {meta['n_rows']} from {META_FILE} key 'n_rows'"
        )
    return Dataset(path=path, meta=meta, data=data)


def _parse_data(raw: bytes, meta: Mapping[str, Any], data_path: Path) -> pd.DataFrame:
    columns: list[str] = list(meta["columns"])
    newline = raw.find(b"\n")
    header_raw = raw if newline < 0 else raw[:newline]
    try:
        header = header_raw.decode("utf-8").rstrip("\r").split(",")
    except UnicodeDecodeError:
        raise DatasetError(f"{data_path}: header is not UTF-8 text; expected {columns}") from None
    if header == [""]:
        raise DatasetError(f"{data_path}: empty file; expected a header line {columns}")
    if header != columns:
        missing = [c for c in columns if c not in header]
        extra = [c for c in header if c not in columns]
        detail = []
        if missing:
            detail.append(f"column {missing[0]!r} missing")
        if extra:
            detail.append(f"column {extra[0]!r} not listed in {META_FILE}")
        if not detail:
            detail.append("columns in a different order")
        raise DatasetError(
            f"{data_path}: {'; '.join(detail)}; expected the columns listed in {META_FILE} {columns}"
        )
    validate_columns(header, where=str(data_path))
    bits = {f"{name}{COUNT_SUFFIX}": int(meta["encoders"][name]["counter_bits"]) for name in ENCODER_NAMES
            if f"{name}{COUNT_SUFFIX}" in columns}
    count_cols = [c for c in columns if c in bits]
    dtypes: dict[str, Any] = {c: np.float64 for c in columns}
    for c in count_cols:
        dtypes[c] = np.uint64
    try:
        with warnings.catch_warnings():  # bad cells are diagnosed below; pandas' cast warnings add nothing
            warnings.simplefilter("ignore", RuntimeWarning)
            frame = pd.read_csv(
                io.BytesIO(raw), header=0, names=columns, dtype=dtypes, engine="c",
                na_filter=True, keep_default_na=True, skip_blank_lines=False,
            )
    except Exception:  # noqa: BLE001 - any parser failure is diagnosed below, column by column
        frame = None
    if frame is None or len(frame.columns) != len(columns):
        _diagnose_parse(raw, columns, count_cols, data_path)
        raise DatasetError(f"{data_path}: cannot be parsed as CSV with columns {columns}")
    for c in columns:
        if c in bits:
            continue
        values = frame[c].to_numpy()
        finite = np.isfinite(values)
        if not finite.all():
            row = int(np.argmin(finite))
            raise DatasetError(
                f"{data_path}: column {c!r} row {row} (line {row + 2}) is {float(values[row])!r}; expected a "
                "finite number"
            )
    for c in count_cols:
        limit = 1 << bits[c]
        values = frame[c].to_numpy()
        if bits[c] < 64 and len(values) and int(values.max()) >= limit:
            row = int(np.argmax(values >= limit))
            raise DatasetError(
                f"{data_path}: column {c!r} row {row} (line {row + 2}) is {int(values[row])}; expected "
                f"an unsigned count below 2**{bits[c]} (encoder counter_bits)"
            )
        if bits[c] <= 62:
            frame[c] = values.astype(np.int64)
    t = frame[TIME_COLUMN].to_numpy()
    if len(t) > 1:
        dt = np.diff(t)
        if not (dt > 0).all():
            row = int(np.argmax(~(dt > 0))) + 1
            kind = "repeats" if dt[row - 1] == 0 else "decreases"
            raise DatasetError(
                f"{data_path}: column {TIME_COLUMN!r} {kind} at row {row} (line {row + 2}: "
                f"{t[row - 1]!r} then {t[row]!r}); expected strictly increasing time"
            )
    return frame


def _diagnose_parse(raw: bytes, columns: list[str], count_cols: list[str], data_path: Path) -> None:
    """Find the first bad line or cell and raise a :class:`DatasetError` naming it."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{data_path}: byte {exc.start} is not UTF-8 text; expected a CSV file") from None
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    n = len(columns)
    for i, line in enumerate(lines[1:], start=2):
        cells = line.rstrip("\r").split(",")
        if len(cells) != n:
            raise DatasetError(
                f"{data_path}: line {i} has {len(cells)} fields; expected {n} (columns {columns})"
            )
        for name, cell in zip(columns, cells, strict=True):
            if name in count_cols:
                if not re.fullmatch(r"\s*\+?\d+\s*", cell):
                    raise DatasetError(
                        f"{data_path}: column {name!r} line {i} is {cell!r}; expected an unsigned "
                        "integer count"
                    )
                continue
            try:
                float(cell)
            except ValueError:
                raise DatasetError(
                    f"{data_path}: column {name!r} line {i} is {cell!r}; expected a number"
                ) from None


def writer_alive(meta: Mapping[str, Any]) -> bool:
    """True if the process that wrote ``meta`` (key ``writer``) still runs on this host.

    ``False`` when the key is absent, names another host, or the process is gone. (A reused
    process id can make this a false ``True``; ``recover_dataset(force=True)`` overrides.)
    """
    writer = meta.get("writer")
    if not isinstance(writer, dict):
        return False
    pid, host = writer.get("pid"), writer.get("host")
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0 or host != socket.gethostname():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists but belongs to someone else
    return True


def recover_dataset(
    path: str | os.PathLike[str], *, reason: str | None = None, force: bool = False
) -> dict[str, Any]:
    """Close a dataset whose writer died: mark it ``aborted`` and drop a partial last line.

    Rows up to the writer's last flush are kept. ``data.csv`` is truncated in place after its
    last complete line (or re-created with its header when missing), the row count and
    checksum are computed and ``meta.json`` is replaced atomically. A dataset that is already
    ``complete`` or ``aborted`` is left untouched.

    Parameters
    ----------
    path : path-like
        Dataset directory.
    reason : str, optional
        Reason to record; by default one saying the run did not finish.
    force : bool
        Recover even though the writing process (``meta.json`` key ``writer``) still seems to
        run on this host. Without it that is a ``DatasetError``: cutting a file that a live
        run is appending to would corrupt it.

    Returns
    -------
    dict
        The metadata after recovery.

    Raises
    ------
    DatasetError
        If the metadata is unreadable or the kept rows do not validate.
    """
    path = Path(path)
    meta = read_meta(path)
    if meta["status"] != STATUS_RUNNING:
        return meta
    if not force and writer_alive(meta):
        raise DatasetError(
            f"{path / META_FILE}: key 'writer' names process {meta['writer']['pid']} on this host, which is "
            "still running: the run may still be writing; expected a dead writer (stop the run, or force)"
        )
    data_path = path / DATA_FILE
    try:
        raw = data_path.read_bytes()
    except FileNotFoundError:
        raw = b""
    kept = _complete_lines(raw)
    if not kept:
        kept = header_line(meta["columns"]).encode("utf-8")
    try:
        return _close_recovered(path, meta, raw, kept, reason)
    except OSError as exc:
        raise storage_error(exc, path, writing="recovering the dataset",
                            kept=f"its rows are still in {DATA_FILE} and {META_FILE} still says 'running'",
                            todo=recover_hint(path)) from None


def _close_recovered(path: Path, meta: dict[str, Any], raw: bytes, kept: bytes,
                     reason: str | None) -> dict[str, Any]:
    """Cut ``data.csv`` to ``kept`` and write the recovered ``meta.json`` (see :func:`recover_dataset`)."""
    data_path = path / DATA_FILE
    if kept != raw:
        with open(data_path, "r+b" if data_path.exists() else "wb") as fh:
            if raw.startswith(kept):
                fh.truncate(len(kept))
            else:
                fh.seek(0)
                fh.write(kept)
                fh.truncate(len(kept))
            fh.flush()
            os.fsync(fh.fileno())
    data = _parse_data(kept, meta, data_path)
    dropped = len(raw) - len(kept) if raw.startswith(kept) else 0
    meta = dict(meta)
    meta.update(
        status=STATUS_ABORTED,
        reason=reason
        or (
            "recovered: the run did not finish (status was 'running'); kept "
            f"{len(data)} rows up to the last flush" + (f", dropped a partial line of {dropped} bytes" if dropped else "")
        ),
        n_rows=int(len(data)),
        data_sha256=hashlib.sha256(kept).hexdigest(),
        recovered_time_utc=utc_now_iso(),
    )
    write_closing_meta(path, meta)  # into the killed writer's reserve where there is one
    return meta


__all__ = [
    "COUNT_COLUMNS",
    "DATA_FILE",
    "DIMENSIONLESS_TOKENS",
    "Dataset",
    "DatasetError",
    "ENCODER_NAMES",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "META_FILE",
    "META_RESERVE_FILE",
    "STATUSES",
    "STATUS_ABORTED",
    "STATUS_COMPLETE",
    "STATUS_RUNNING",
    "TIME_COLUMN",
    "TRUTH_PREFIX",
    "UNIT_SUFFIXES",
    "FLOAT_DIGITS",
    "REQUIRED_META_KEYS",
    "column_unit",
    "header_line",
    "json_text",
    "new_meta",
    "parameter_hash",
    "read_dataset",
    "read_meta",
    "recover_dataset",
    "row_template",
    "cell_format",
    "software_provenance",
    "validate_columns",
    "write_dataset",
    "write_closing_meta",
    "write_json_atomic",
    "fsync_directory",
    "writer_alive",
]
