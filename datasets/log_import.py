"""Import foreign CSV logs (e.g. a 20-sim 4C export) as dhcvt datasets through a column map.

The column map is a TOML file (full description in ``datasets/FORMAT.md``, example in
``datasets/examples/20sim-4c-map.toml``)::

    [source]
    delimiter = ","           # field separator of the log
    comment = "#"             # lines starting with it are skipped (optional)
    skip_rows = 0             # lines before the header (optional)
    time_column = "time"      # source column holding time
    time_scale = 1.0          # multiply to get s (0.001 for a log in ms)
    start_at_zero = true      # shift time so the first sample is t_s = 0 (optional)
    duplicate_times = "error" # or "keep_last": drop earlier rows that repeat a time stamp

    [experiment]
    name = "sweep-20sim"      # experiment name to record
    backend = "20-sim 4C"     # recorded as rig.backend
    parameters = { note = "manual sweep" }   # free, recorded as the experiment's parameters

    [encoders.motor]          # one table per encoder: flywheel, load, motor (all three)
    source = 'plant\\motor_encoder'
    unit = "rad"              # unit of the source values: counts, rad, deg or rev
    scale = 1.0               # multiply the source value first
    counts_per_rev = 2000     # counts per revolution to record (and to convert angles)
    counter_bits = 32         # counter width to record; counts wrap modulo 2**counter_bits

    [columns.motor_angle_cmd_rad]   # any further column: dataset name (with its unit suffix)
    source = 'controller\\motor_setpoint'
    scale = 1.0               # dataset value = scale · source value + offset
    offset = 0.0

A map may start from a *preset* (top-level key ``preset = "20sim-4c"``, files in
``datasets/presets/``): the preset's tables are the defaults, the map's own keys win. A
``source`` names a log column exactly, or by the last part of its backslash-separated model path
(``'ENC_FLY'`` for ``"DHCVT\\Sensors\\ENC_FLY"``) when that part is unique in the log.

Conversion: an encoder value x (after ``scale``) becomes counts ``round(x·cpr/(2π))`` for
``rad``, ``round(x·cpr/360)`` for ``deg``, ``round(x·cpr)`` for ``rev`` and ``round(x)`` for
``counts``, then wraps to ``[0, 2**counter_bits)`` as a hardware counter would.
"""

from __future__ import annotations

import hashlib
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dhcvt.datasets.dataset import (
    COUNT_COLUMNS,
    ENCODER_NAMES,
    TIME_COLUMN,
    DatasetError,
    validate_columns,
    write_dataset,
)

ENCODER_UNITS: Mapping[str, float] = {
    "counts": 0.0,  # marker: no conversion
    "rad": 2.0 * math.pi,
    "deg": 360.0,
    "rev": 1.0,
}

_SOURCE_KEYS = {"delimiter", "comment", "skip_rows", "time_column", "time_scale", "start_at_zero", "duplicate_times"}
_EXPERIMENT_KEYS = {"name", "backend", "parameters"}
_ENCODER_KEYS = {"source", "unit", "scale", "counts_per_rev", "counter_bits"}
_COLUMN_KEYS = {"source", "scale", "offset"}


@dataclass(frozen=True)
class EncoderMap:
    """How one encoder column is read from the log."""

    source: str
    counts_per_rev: int | None
    unit: str = "counts"
    scale: float = 1.0
    counter_bits: int | None = None


@dataclass(frozen=True)
class ColumnMap:
    """How one further column is read: ``value = scale · source + offset``."""

    name: str
    source: str
    scale: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class LogMap:
    """A parsed column-map file (see the module docstring for the TOML layout)."""

    time_column: str
    encoders: tuple[tuple[str, EncoderMap], ...]
    columns: tuple[ColumnMap, ...] = ()
    delimiter: str = ","
    comment: str | None = None
    skip_rows: int = 0
    time_scale: float = 1.0
    start_at_zero: bool = False
    duplicate_times: str = "error"
    experiment: str = "imported"
    backend: str = "import"
    parameters: tuple[tuple[str, Any], ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["encoders"] = {name: asdict(spec) for name, spec in self.encoders}
        d["columns"] = [asdict(c) for c in self.columns]
        d["parameters"] = dict(self.parameters)
        return d


def _check_keys(table: Any, allowed: set[str], where: str, path: Path) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise DatasetError(f"{path}: [{where}] is {type(table).__name__}; expected a table")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise DatasetError(f"{path}: [{where}] key {unknown[0]!r} unknown; expected keys {sorted(allowed)}")
    return table


def _get(table: Mapping[str, Any], key: str, kind: type | tuple[type, ...], where: str, path: Path, default: Any = ...) -> Any:
    if key not in table:
        if default is ...:
            raise DatasetError(f"{path}: [{where}] key {key!r} missing")
        return default
    value = table[key]
    if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        raise DatasetError(f"{path}: [{where}] key {key!r} is {value!r}; expected {kind}")
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise DatasetError(f"{path}: [{where}] key {key!r} is {value!r}; expected {names}")
    if isinstance(value, float) and not math.isfinite(value):
        raise DatasetError(f"{path}: [{where}] key {key!r} is {value!r}; expected a finite number")
    return value


#: Column-map presets shipped with the package (``datasets/presets/NAME.toml``).
PRESETS_DIR = Path(__file__).resolve().parent / "presets"


def preset_names() -> list[str]:
    """Names of the shipped column-map presets."""
    return sorted(p.stem for p in PRESETS_DIR.glob("*.toml"))


def _with_preset(doc: dict[str, Any], path: Path) -> dict[str, Any]:
    name = doc["preset"]
    if not isinstance(name, str) or not (PRESETS_DIR / f"{name}.toml").is_file():
        raise DatasetError(f"{path}: [top level] key 'preset' is {name!r}; expected one of {preset_names()}")
    base = tomllib.loads((PRESETS_DIR / f"{name}.toml").read_text(encoding="utf-8"))
    merged: dict[str, Any] = {}
    for key in set(base) | set(doc):
        if key == "preset":
            continue
        b, d = base.get(key), doc.get(key)
        merged[key] = {**b, **d} if isinstance(b, dict) and isinstance(d, dict) else (d if d is not None else b)
    return merged


def load_log_map(path: str | os.PathLike[str]) -> LogMap:
    """Read and validate a column-map TOML file.

    Raises
    ------
    DatasetError
        For a missing or unknown key, a wrong type, or a dataset column name without a unit;
        the message names the file, table and key.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(f"{path}: column map file missing") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: not valid TOML ({exc})") from None
    _check_keys(doc, {"preset", "source", "experiment", "encoders", "columns"}, "top level", path)
    if "preset" in doc:
        doc = _with_preset(doc, path)
    source = _check_keys(doc.get("source", {}), _SOURCE_KEYS, "source", path)
    experiment = _check_keys(doc.get("experiment", {}), _EXPERIMENT_KEYS, "experiment", path)
    encoders_doc = _check_keys(doc.get("encoders", {}), set(ENCODER_NAMES), "encoders", path)
    columns_doc = doc.get("columns", {})
    if not isinstance(columns_doc, dict):
        raise DatasetError(f"{path}: [columns] is {type(columns_doc).__name__}; expected a table of tables")

    encoders = []
    for name in ENCODER_NAMES:
        if name not in encoders_doc:
            raise DatasetError(
                f"{path}: [encoders.{name}] missing; expected a table for each of {list(ENCODER_NAMES)}"
            )
        where = f"encoders.{name}"
        t = _check_keys(encoders_doc[name], _ENCODER_KEYS, where, path)
        unit = _get(t, "unit", str, where, path, "counts")
        if unit not in ENCODER_UNITS:
            raise DatasetError(f"{path}: [{where}] key 'unit' is {unit!r}; expected one of {list(ENCODER_UNITS)}")
        cpr = _get(t, "counts_per_rev", int, where, path, None)
        bits = _get(t, "counter_bits", int, where, path, None)
        if cpr is not None and cpr <= 0:
            raise DatasetError(f"{path}: [{where}] key 'counts_per_rev' is {cpr}; expected a positive integer")
        if bits is not None and not 8 <= bits <= 62:
            raise DatasetError(f"{path}: [{where}] key 'counter_bits' is {bits}; expected an integer in [8, 62]")
        encoders.append((name, EncoderMap(
            source=_get(t, "source", str, where, path), counts_per_rev=cpr, unit=unit,
            scale=float(_get(t, "scale", (int, float), where, path, 1.0)), counter_bits=bits,
        )))

    columns = []
    for name, t in columns_doc.items():
        where = f"columns.{name}"
        t = _check_keys(t, _COLUMN_KEYS, where, path)
        columns.append(ColumnMap(
            name=name, source=_get(t, "source", str, where, path),
            scale=float(_get(t, "scale", (int, float), where, path, 1.0)),
            offset=float(_get(t, "offset", (int, float), where, path, 0.0)),
        ))
    names = [TIME_COLUMN, *COUNT_COLUMNS, *(c.name for c in columns)]
    validate_columns(names, where=f"{path}: [columns]")

    duplicate_times = _get(source, "duplicate_times", str, "source", path, "error")
    if duplicate_times not in ("error", "keep_last"):
        raise DatasetError(
            f"{path}: [source] key 'duplicate_times' is {duplicate_times!r}; expected 'error' or 'keep_last'"
        )
    delimiter = _get(source, "delimiter", str, "source", path, ",")
    if len(delimiter) != 1:
        raise DatasetError(f"{path}: [source] key 'delimiter' is {delimiter!r}; expected one character")
    skip_rows = _get(source, "skip_rows", int, "source", path, 0)
    if skip_rows < 0:
        raise DatasetError(f"{path}: [source] key 'skip_rows' is {skip_rows}; expected >= 0")
    time_scale = float(_get(source, "time_scale", (int, float), "source", path, 1.0))
    if not time_scale > 0:
        raise DatasetError(f"{path}: [source] key 'time_scale' is {time_scale}; expected > 0")
    parameters = _get(experiment, "parameters", dict, "experiment", path, {})
    return LogMap(
        time_column=_get(source, "time_column", str, "source", path),
        encoders=tuple(encoders),
        columns=tuple(columns),
        delimiter=delimiter,
        comment=_get(source, "comment", str, "source", path, None),
        skip_rows=skip_rows,
        time_scale=time_scale,
        start_at_zero=_get(source, "start_at_zero", bool, "source", path, False),
        duplicate_times=duplicate_times,
        experiment=_get(experiment, "name", str, "experiment", path, "imported"),
        backend=_get(experiment, "backend", str, "experiment", path, "import"),
        parameters=tuple(sorted(parameters.items())),
    )


def _resolve_source(frame: pd.DataFrame, source: str, log_path: Path, key: str) -> str:
    """The log column ``source`` names: exactly, or by the last part of a backslash path."""
    if source in frame.columns:
        return source
    tails = [c for c in frame.columns if str(c).rsplit("\\", 1)[-1] == source]
    if len(tails) == 1:
        return tails[0]
    if len(tails) > 1:
        raise DatasetError(
            f"{log_path}: column {source!r} (from map key {key}) is ambiguous: it ends {tails}; give the whole path"
        )
    raise DatasetError(
        f"{log_path}: column {source!r} (from map key {key}) missing; the log has columns {list(frame.columns)}"
    )


def _column(frame: pd.DataFrame, source: str, log_path: Path, key: str) -> np.ndarray:
    source = _resolve_source(frame, source, log_path, key)
    values = pd.to_numeric(frame[source], errors="coerce").to_numpy(dtype=float)
    bad = ~np.isfinite(values)
    if bad.any():
        row = int(np.argmax(bad))
        raise DatasetError(
            f"{log_path}: column {source!r} row {row} is {frame[source].iloc[row]!r}; expected a finite number"
        )
    return values


def import_log(
    log_path: str | os.PathLike[str],
    map_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    rig: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Convert a foreign CSV log into a dataset directory.

    Parameters
    ----------
    log_path : path-like
        The CSV log (e.g. a 20-sim 4C export).
    map_path : path-like
        The column-map TOML file (:func:`load_log_map`).
    out_dir : path-like
        New dataset directory.
    rig : path-like, optional
        Partial rig file (:mod:`dhcvt.datasets.rig_description`): recorded as the dataset's rig
        parameters (``meta['rig']['parameters']``, ``parameters_file``); its encoder
        resolutions win over the map's. An encoder's ``counts_per_rev`` must come from one of
        them; ``counter_bits`` defaults to 32.

    Returns
    -------
    dict
        The ``meta.json`` written (status ``complete``; ``import`` records the source file,
        its SHA-256 and the map).

    Raises
    ------
    DatasetError
        Missing or non-numeric source column, time not strictly increasing, bad map.
    """
    from dhcvt.datasets.rig_description import load_rig_description

    log_path, map_path = Path(log_path), Path(map_path)
    spec = load_log_map(map_path)
    description = load_rig_description(rig) if rig is not None else None
    resolution: dict[str, tuple[int, int]] = {}
    for name, enc in spec.encoders:
        given = dict(description.encoders.get(name, {})) if description is not None else {}
        cpr = given.get("counts_per_rev", enc.counts_per_rev)
        bits = given.get("counter_bits", enc.counter_bits if enc.counter_bits is not None else 32)
        if cpr is None:
            raise DatasetError(
                f"{map_path}: [encoders.{name}] key 'counts_per_rev' missing; expected it in the map or as "
                f"encoders.{name}.counts_per_rev in a --rig file"
            )
        resolution[name] = (int(cpr), int(bits))
    try:
        raw = log_path.read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"{log_path}: log file missing") from None
    try:
        import io

        frame = pd.read_csv(
            io.BytesIO(raw), sep=spec.delimiter, comment=spec.comment, skiprows=spec.skip_rows,
            skipinitialspace=True, dtype=str, keep_default_na=False, engine="python",
        )
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, ValueError) as exc:
        raise DatasetError(f"{log_path}: cannot be parsed as CSV with delimiter {spec.delimiter!r} ({exc})") from None
    frame.columns = [str(c).strip() for c in frame.columns]

    t_s = _column(frame, spec.time_column, log_path, "[source] time_column") * spec.time_scale
    data: dict[str, Any] = {TIME_COLUMN: t_s}
    for name, enc in spec.encoders:
        x = _column(frame, enc.source, log_path, f"[encoders.{name}] source") * enc.scale
        per_rev = ENCODER_UNITS[enc.unit]
        cpr, bits = resolution[name]
        counts = np.rint(x if per_rev == 0.0 else x * cpr / per_rev).astype(np.int64)
        data[f"{name}_counts"] = np.mod(counts, np.int64(1) << bits)
    for col in spec.columns:
        data[col.name] = _column(frame, col.source, log_path, f"[columns.{col.name}] source") * col.scale + col.offset
    out = pd.DataFrame(data)

    if spec.duplicate_times == "keep_last":
        out = out[~out[TIME_COLUMN].duplicated(keep="last")].reset_index(drop=True)
    if len(out) > 1:
        dt = np.diff(out[TIME_COLUMN].to_numpy())
        if not (dt > 0).all():
            row = int(np.argmax(~(dt > 0))) + 1
            raise DatasetError(
                f"{log_path}: column {spec.time_column!r} is not strictly increasing at row {row} "
                f"({out[TIME_COLUMN].iloc[row - 1]!r} then {out[TIME_COLUMN].iloc[row]!r} s); expected "
                "increasing time (set [source] duplicate_times = 'keep_last' to drop repeated stamps)"
            )
    if spec.start_at_zero and len(out):
        out[TIME_COLUMN] = out[TIME_COLUMN] - out[TIME_COLUMN].iloc[0]
    period = float(np.median(np.diff(out[TIME_COLUMN].to_numpy()))) if len(out) > 1 else None
    return write_dataset(
        out_dir,
        out,
        experiment=spec.experiment,
        parameters=dict(spec.parameters),
        encoders=resolution,
        backend=spec.backend,
        control_period_s=period,
        rig_parameters=None if description is None else description.to_parameters(),
        rig_description={} if description is None else {"parameters_file": str(rig), "partial": True},
        extra={
            "import": {
                "source_file": str(log_path),
                "source_sha256": hashlib.sha256(raw).hexdigest(),
                "map_file": str(map_path),
                "map": spec.to_dict(),
            }
        },
    )


__all__ = ["ColumnMap", "EncoderMap", "LogMap", "PRESETS_DIR", "import_log", "load_log_map", "preset_names"]
