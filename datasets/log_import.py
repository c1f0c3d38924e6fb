"""Import foreign CSV logs (e.g. a 20-sim 4C export) as dhcvt datasets through a column map.

The column map is a TOML file (full description in ``datasets/FORMAT.md``, example in
``datasets/examples/20sim-4c-map.toml``)::

    [source]
    delimiter = ","           # field separator of the log, or "whitespace" (runs of blanks)
    comment = "#"             # lines starting with it are skipped (optional)
    skip_rows = 0             # lines before the header (optional)
    names = ["V", "I", "t"]   # headerless file: the column names by position (optional)
    time_column = "time"      # source column holding time
    time_unit = "s"           # s, ms or us (or time_scale: multiply to get s)
    start_at_zero = true      # shift time so the first sample is t_s = 0 (optional)
    duplicate_times = "error" # or "keep_last" / "keep_first" of the rows repeating a stamp
    backward_times = "error"  # or "drop": rows stamped before the previous kept one
    max_gap_s = 1.0           # a longer gap starts a new run (column run_index; optional)

    [experiment]
    name = "sweep-20sim"      # experiment name to record
    backend = "20-sim 4C"     # recorded as rig.backend
    parameters = { note = "manual sweep" }   # free, recorded as the experiment's parameters

    [encoders.motor]          # one table per encoder the log has: flywheel, load, motor
    source = 'plant\\motor_encoder'
    unit = "rad"              # unit of the source values: counts, rad, deg or rev
    scale = 1.0               # multiply the source value first
    counts_per_rev = 2000     # counts per revolution to record (and to convert angles)
    counter_bits = 32         # counter width to record; counts wrap modulo 2**counter_bits

    [speeds.flywheel]         # a speed channel (tachometer, hall sensor): NAME_velocity_rad_per_s
    source = "rpm"
    unit = "rpm"              # rpm, rad/s, Hz (rev/s) or deg/s

    [columns.motor_angle_cmd_rad]   # any further column: dataset name (with its unit suffix)
    source = 'controller\\motor_setpoint'
    scale = 1.0               # dataset value = scale · source value + offset
    offset = 0.0

A map may start from a *preset* (top-level key ``preset = "20sim-4c"``, files in
``datasets/presets/``): the preset's tables are the defaults, the map's own keys win. A
``source`` names a log column exactly, or by the last part of its backslash-separated model path
(``'ENC_FLY'`` for ``"DHCVT\\Sensors\\ENC_FLY"``) when that part is unique in the log.

Every table but ``[source]`` is optional: a log carries the channels it has (an encoder, a speed,
a sphere angle, a drive torque, ...), and each fit names the channel it needs when it is missing.
Lines with the wrong number of fields or a non-numeric cell in a mapped column are skipped and
listed with their line numbers in ``meta.json`` key ``import.skipped_lines``
(``strict=True`` refuses them).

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
    ENCODER_NAMES,
    TIME_COLUMN,
    DatasetError,
    validate_columns,
    write_dataset,
)
from dhcvt.datasets.log_text import WHITESPACE, LogTable, read_log_text

ENCODER_UNITS: Mapping[str, float] = {
    "counts": 0.0,  # marker: no conversion
    "rad": 2.0 * math.pi,
    "deg": 360.0,
    "rev": 1.0,
}
#: Speed units of a ``[speeds.NAME]`` table: factor to rad/s.
SPEED_UNITS: Mapping[str, float] = {
    "rad/s": 1.0,
    "rpm": 2.0 * math.pi / 60.0,
    "Hz": 2.0 * math.pi,
    "deg/s": math.pi / 180.0,
}
#: Time units of ``[source] time_unit``: factor to s.
TIME_UNITS: Mapping[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
#: Dataset column of a speed channel ``[speeds.NAME]``.
SPEED_COLUMN = "{name}_velocity_rad_per_s"
#: Dataset column numbering the runs of a log split at its time gaps (``[source] max_gap_s``).
RUN_COLUMN = "run_index"

_SOURCE_KEYS = {"delimiter", "comment", "skip_rows", "names", "time_column", "time_scale", "time_unit",
                "start_at_zero", "duplicate_times", "backward_times", "max_gap_s"}
_EXPERIMENT_KEYS = {"name", "backend", "parameters"}
_ENCODER_KEYS = {"source", "unit", "scale", "counts_per_rev", "counter_bits"}
_SPEED_KEYS = {"source", "unit", "scale"}
_COLUMN_KEYS = {"source", "scale", "offset"}
_DUPLICATE_CHOICES = ("error", "keep_last", "keep_first")
_BACKWARD_CHOICES = ("error", "drop")


@dataclass(frozen=True)
class EncoderMap:
    """How one encoder column is read from the log."""

    source: str
    counts_per_rev: int | None
    unit: str = "counts"
    scale: float = 1.0
    counter_bits: int | None = None


@dataclass(frozen=True)
class SpeedMap:
    """How one speed channel is read: ``ω = scale · source · SPEED_UNITS[unit]`` (rad/s)."""

    source: str
    unit: str = "rad/s"
    scale: float = 1.0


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
    speeds: tuple[tuple[str, SpeedMap], ...] = ()
    delimiter: str = ","
    comment: str | None = None
    skip_rows: int = 0
    names: tuple[str, ...] | None = None
    time_scale: float = 1.0
    start_at_zero: bool = False
    duplicate_times: str = "error"
    backward_times: str = "error"
    max_gap_s: float | None = None
    experiment: str = "imported"
    backend: str = "import"
    parameters: tuple[tuple[str, Any], ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["encoders"] = {name: asdict(spec) for name, spec in self.encoders}
        d["speeds"] = {name: asdict(spec) for name, spec in self.speeds}
        d["columns"] = [asdict(c) for c in self.columns]
        d["names"] = None if self.names is None else list(self.names)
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
    _check_keys(doc, {"preset", "source", "experiment", "encoders", "speeds", "columns"}, "top level", path)
    if "preset" in doc:
        doc = _with_preset(doc, path)
    source = _check_keys(doc.get("source", {}), _SOURCE_KEYS, "source", path)
    experiment = _check_keys(doc.get("experiment", {}), _EXPERIMENT_KEYS, "experiment", path)
    encoders_doc = _check_keys(doc.get("encoders", {}), set(ENCODER_NAMES), "encoders", path)
    columns_doc = doc.get("columns", {})
    if not isinstance(columns_doc, dict):
        raise DatasetError(f"{path}: [columns] is {type(columns_doc).__name__}; expected a table of tables")

    speeds_doc = _check_keys(doc.get("speeds", {}), set(ENCODER_NAMES), "speeds", path)
    encoders = []
    for name in ENCODER_NAMES:
        if name not in encoders_doc:
            continue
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

    speeds = []
    for name in ENCODER_NAMES:
        if name not in speeds_doc:
            continue
        where = f"speeds.{name}"
        t = _check_keys(speeds_doc[name], _SPEED_KEYS, where, path)
        unit = _get(t, "unit", str, where, path, "rad/s")
        if unit not in SPEED_UNITS:
            raise DatasetError(f"{path}: [{where}] key 'unit' is {unit!r}; expected one of {list(SPEED_UNITS)}")
        speeds.append((name, SpeedMap(source=_get(t, "source", str, where, path), unit=unit,
                                      scale=float(_get(t, "scale", (int, float), where, path, 1.0)))))

    columns = []
    for name, t in columns_doc.items():
        where = f"columns.{name}"
        t = _check_keys(t, _COLUMN_KEYS, where, path)
        columns.append(ColumnMap(
            name=name, source=_get(t, "source", str, where, path),
            scale=float(_get(t, "scale", (int, float), where, path, 1.0)),
            offset=float(_get(t, "offset", (int, float), where, path, 0.0)),
        ))
    if not (encoders or speeds or columns):
        raise DatasetError(
            f"{path}: no channel mapped; expected at least one [encoders.NAME], [speeds.NAME] or [columns.NAME] table"
        )
    names = [TIME_COLUMN, *(f"{n}_counts" for n, _ in encoders), *(SPEED_COLUMN.format(name=n) for n, _ in speeds),
             *(c.name for c in columns)]
    validate_columns(names, where=f"{path}: [columns]")

    duplicate_times = _get(source, "duplicate_times", str, "source", path, "error")
    if duplicate_times not in _DUPLICATE_CHOICES:
        raise DatasetError(
            f"{path}: [source] key 'duplicate_times' is {duplicate_times!r}; expected one of {list(_DUPLICATE_CHOICES)}"
        )
    backward_times = _get(source, "backward_times", str, "source", path, "error")
    if backward_times not in _BACKWARD_CHOICES:
        raise DatasetError(
            f"{path}: [source] key 'backward_times' is {backward_times!r}; expected one of {list(_BACKWARD_CHOICES)}"
        )
    delimiter = _get(source, "delimiter", str, "source", path, ",")
    if len(delimiter) != 1 and delimiter != WHITESPACE:
        raise DatasetError(
            f"{path}: [source] key 'delimiter' is {delimiter!r}; expected one character or {WHITESPACE!r}"
        )
    log_names = _get(source, "names", list, "source", path, None)
    if log_names is not None and (not log_names or not all(isinstance(n, str) and n for n in log_names)
                                  or len(set(log_names)) != len(log_names)):
        raise DatasetError(
            f"{path}: [source] key 'names' is {log_names!r}; expected distinct column names, one per field"
        )
    max_gap_s = _get(source, "max_gap_s", (int, float), "source", path, None)
    if max_gap_s is not None and not max_gap_s > 0:
        raise DatasetError(f"{path}: [source] key 'max_gap_s' is {max_gap_s}; expected a time in s > 0")
    skip_rows = _get(source, "skip_rows", int, "source", path, 0)
    if skip_rows < 0:
        raise DatasetError(f"{path}: [source] key 'skip_rows' is {skip_rows}; expected >= 0")
    time_scale = float(_get(source, "time_scale", (int, float), "source", path, 1.0))
    if not time_scale > 0:
        raise DatasetError(f"{path}: [source] key 'time_scale' is {time_scale}; expected > 0")
    if "time_unit" in source:
        unit = _get(source, "time_unit", str, "source", path)
        if unit not in TIME_UNITS:
            raise DatasetError(f"{path}: [source] key 'time_unit' is {unit!r}; expected one of {list(TIME_UNITS)}")
        if "time_scale" in source and time_scale != TIME_UNITS[unit]:
            raise DatasetError(
                f"{path}: [source] keys 'time_unit' ({unit!r}) and 'time_scale' ({time_scale}) disagree; give one"
            )
        time_scale = TIME_UNITS[unit]
    parameters = _get(experiment, "parameters", dict, "experiment", path, {})
    return LogMap(
        time_column=_get(source, "time_column", str, "source", path),
        encoders=tuple(encoders),
        columns=tuple(columns),
        speeds=tuple(speeds),
        delimiter=delimiter,
        comment=_get(source, "comment", str, "source", path, None),
        skip_rows=skip_rows,
        names=None if log_names is None else tuple(log_names),
        time_scale=time_scale,
        start_at_zero=_get(source, "start_at_zero", bool, "source", path, False),
        duplicate_times=duplicate_times,
        backward_times=backward_times,
        max_gap_s=None if max_gap_s is None else float(max_gap_s),
        experiment=_get(experiment, "name", str, "experiment", path, "imported"),
        backend=_get(experiment, "backend", str, "experiment", path, "import"),
        parameters=tuple(sorted(parameters.items())),
    )


def _resolve_source(names: tuple[str, ...], source: str, log_path: Path, key: str) -> str:
    """The log column ``source`` names: exactly, or by the last part of a backslash path."""
    if source in names:
        return source
    tails = [c for c in names if str(c).rsplit("\\", 1)[-1] == source]
    if len(tails) == 1:
        return tails[0]
    if len(tails) > 1:
        raise DatasetError(
            f"{log_path}: column {source!r} (from map key {key}) is ambiguous: it ends {tails}; give the whole path"
        )
    raise DatasetError(
        f"{log_path}: column {source!r} (from map key {key}) missing; the log has columns {list(names)}"
    )


def _log_names(raw: bytes, spec: LogMap, log_path: Path) -> tuple[str, ...]:
    """The log's column names: the map's ``names`` or the header line (nothing converted yet)."""
    if spec.names is not None:
        return spec.names
    head = read_log_text(raw, delimiter=spec.delimiter, comment=spec.comment, skip_rows=spec.skip_rows,
                         wanted=(), where=str(log_path), max_rows=0)
    return head.names


@dataclass(frozen=True)
class _TimeCleaning:
    """What the time-stamp rules of the map removed or split (recorded in ``import``)."""

    keep: np.ndarray
    dropped: list[tuple[int, str]]
    run_index: np.ndarray | None
    gaps: list[dict[str, float]]


def _clean_times(t_s: np.ndarray, lines: np.ndarray, spec: LogMap, log_path: Path) -> _TimeCleaning:
    """Apply ``duplicate_times``, ``backward_times`` and ``max_gap_s`` (module docstring)."""
    n = t_s.size
    keep = np.ones(n, dtype=bool)
    dropped: list[tuple[int, str]] = []
    if spec.duplicate_times != "error" and n > 1:
        same_next = np.concatenate((t_s[1:] == t_s[:-1], [False]))
        same_prev = np.concatenate(([False], t_s[1:] == t_s[:-1]))
        repeat = same_next if spec.duplicate_times == "keep_last" else same_prev
        for k in np.nonzero(repeat)[0]:
            dropped.append((int(lines[k]), f"time {float(t_s[k])!r} s repeated ({spec.duplicate_times})"))
        keep &= ~repeat
    last = -math.inf
    for k in np.nonzero(keep)[0]:
        if t_s[k] > last:
            last = t_s[k]
            continue
        what = "repeats" if t_s[k] == last else "goes back"
        if spec.backward_times == "drop" and what == "goes back":
            keep[k] = False
            dropped.append((int(lines[k]), f"time {float(t_s[k])!r} s {what} "
                                           f"(previous {float(last)!r} s; backward_times drop)"))
            continue
        hint = ("set [source] duplicate_times = 'keep_last'" if what == "repeats"
                else "set [source] backward_times = 'drop'")
        raise DatasetError(
            f"{log_path}: column {spec.time_column!r} {what} at line {int(lines[k])} ({float(last)!r} then "
            f"{float(t_s[k])!r} s); "
            f"expected increasing time ({hint} to drop such rows)"
        )
    run_index = None
    gaps: list[dict[str, float]] = []
    if spec.max_gap_s is not None:
        t_kept = t_s[keep]
        jump = np.diff(t_kept) > spec.max_gap_s
        run_index = np.concatenate(([0], np.cumsum(jump))).astype(float)
        for k in np.nonzero(jump)[0]:
            gaps.append({"after_s": float(t_kept[k]), "before_s": float(t_kept[k + 1]),
                         "gap_s": float(t_kept[k + 1] - t_kept[k])})
    return _TimeCleaning(keep, dropped, run_index, gaps)


def _lines_record(lines: list[tuple[int, str]], limit: int = 200) -> dict[str, Any]:
    return {"count": len(lines), "lines": [{"line": n, "reason": r} for n, r in lines[:limit]],
            "listed": min(len(lines), limit)}


def import_log(
    log_path: str | os.PathLike[str],
    map_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    rig: str | os.PathLike[str] | None = None,
    strict: bool = False,
) -> dict[str, Any]:
    """Convert a foreign text log into a dataset directory.

    Parameters
    ----------
    log_path : path-like
        The log (a 20-sim 4C CSV export, a headerless whitespace-separated instrument log, ...).
    map_path : path-like
        The column-map TOML file (:func:`load_log_map`).
    out_dir : path-like
        New dataset directory.
    rig : path-like, optional
        Partial rig file (:mod:`dhcvt.datasets.rig_description`): recorded as the dataset's rig
        parameters (``meta['rig']['parameters']``, ``parameters_file``); its encoder
        resolutions win over the map's. An encoder's ``counts_per_rev`` must come from one of
        them; ``counter_bits`` defaults to 32.
    strict : bool
        Refuse a log with malformed lines instead of skipping them.

    Returns
    -------
    dict
        The ``meta.json`` written (status ``complete``; ``import`` records the source file,
        its SHA-256, the map, the skipped lines and rows with their line numbers, and the runs
        the time gaps split the log into).

    Raises
    ------
    DatasetError
        Missing source column, bad map, time not increasing (unless the map says how to treat
        it), malformed lines with ``strict``, nothing left to import.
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
    names = _log_names(raw, spec, log_path)
    sources = {"time": _resolve_source(names, spec.time_column, log_path, "[source] time_column")}
    for name, enc in spec.encoders:
        sources[f"encoder {name}"] = _resolve_source(names, enc.source, log_path, f"[encoders.{name}] source")
    for name, sp in spec.speeds:
        sources[f"speed {name}"] = _resolve_source(names, sp.source, log_path, f"[speeds.{name}] source")
    for col in spec.columns:
        sources[f"column {col.name}"] = _resolve_source(names, col.source, log_path, f"[columns.{col.name}] source")
    table: LogTable = read_log_text(
        raw, delimiter=spec.delimiter, comment=spec.comment, skip_rows=spec.skip_rows, names=spec.names,
        wanted=sorted(set(sources.values())), where=str(log_path),
    )
    if strict and table.skipped:
        shown = "; ".join(f"line {n}: {r}" for n, r in table.skipped[:5])
        raise DatasetError(
            f"{log_path}: {len(table.skipped)} malformed line(s) ({shown}); expected every data line complete "
            "(without --strict they are skipped and listed in the import record)"
        )
    t_s = table.columns[sources["time"]] * spec.time_scale
    cleaning = _clean_times(t_s, table.line_numbers, spec, log_path)
    keep = cleaning.keep
    if int(keep.sum()) < 2:
        raise DatasetError(f"{log_path}: {int(keep.sum())} usable data line(s); expected at least 2")
    data: dict[str, Any] = {TIME_COLUMN: t_s[keep]}
    for name, enc in spec.encoders:
        x = table.columns[sources[f"encoder {name}"]][keep] * enc.scale
        per_rev = ENCODER_UNITS[enc.unit]
        cpr, bits = resolution[name]
        counts = np.rint(x if per_rev == 0.0 else x * cpr / per_rev).astype(np.int64)
        data[f"{name}_counts"] = np.mod(counts, np.int64(1) << bits)
    for name, sp in spec.speeds:
        rad_per_s = sp.scale * SPEED_UNITS[sp.unit]
        data[SPEED_COLUMN.format(name=name)] = table.columns[sources[f"speed {name}"]][keep] * rad_per_s
    for col in spec.columns:
        data[col.name] = table.columns[sources[f"column {col.name}"]][keep] * col.scale + col.offset
    if cleaning.run_index is not None:
        if RUN_COLUMN in data:
            raise DatasetError(f"{map_path}: [columns.{RUN_COLUMN}] clashes with [source] max_gap_s, which writes it")
        data[RUN_COLUMN] = cleaning.run_index
    out = pd.DataFrame(data)
    if spec.start_at_zero:
        t_first = float(out[TIME_COLUMN].iloc[0])
        out[TIME_COLUMN] = out[TIME_COLUMN] - t_first
        for gap in cleaning.gaps:  # in the dataset's time
            gap["after_s"] -= t_first
            gap["before_s"] -= t_first
    t_out = out[TIME_COLUMN].to_numpy()
    period = float(np.median(np.diff(t_out)))
    runs = []
    run_ids = cleaning.run_index if cleaning.run_index is not None else np.zeros(t_out.size)
    for r in np.unique(run_ids):
        idx = np.nonzero(run_ids == r)[0]
        runs.append({"run_index": int(r), "t_start_s": float(t_out[idx[0]]), "t_end_s": float(t_out[idx[-1]]),
                     "n_rows": int(idx.size)})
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
                "skipped_lines": _lines_record(table.skipped),
                "dropped_rows": _lines_record(cleaning.dropped),
                "time_gaps": cleaning.gaps,
                "runs": runs,
                "sampling_s": {"median": period, "min": float(np.min(np.diff(t_out))),
                               "max": float(np.max(np.diff(t_out)))},
            }
        },
    )


__all__ = ["ColumnMap", "EncoderMap", "LogMap", "RUN_COLUMN", "SPEED_COLUMN", "SPEED_UNITS", "SpeedMap",
           "TIME_UNITS", "PRESETS_DIR", "import_log", "load_log_map", "preset_names"]
