"""Partial rig descriptions: what identification needs to know about a rig that a log does not carry.

A log exported from another tool (a 20-sim 4C CSV, say) records encoder counts and commands,
not the rig's inertias or its ratio map. A *partial rig file* gives them, in the same TOML keys as
the simulator's full rig files (``acquisition/rigs/*.toml``), so one can be cut down from the
other. Only the keys of :data:`RIG_KEYS` are read; every one is optional::

    drive_torque_limit_Nm = 3.0                # drive envelope (spin-up inertia estimate)
    drive_no_load_speed_rad_per_s = 120.0

    [drive_train]
    flywheel_inertia_kg_m2 = 0.0155            # input inertia: scales the coast-down rates
    load_inertia_kg_m2 = 0.00063               # load side (with the fixed hemisphere below)
    fixed_hemisphere_inertia_kg_m2 = 0.00014

    [ratio_map]                                # report eq. 5.1
    planetary_constant = 3.55205047318612
    fixed_ratio = 0.9629771113870054

    [motor_to_sphere]                          # nominal rigid relation, appendix A.2
    reduction = 201.57142857142856
    sphere_angle_at_motor_zero_rad = 0.8712735655310914

    [encoders.motor]                           # encoder resolutions (flywheel, load, motor)
    counts_per_rev = 4096
    counter_bits = 16

A full rig file is a valid partial one: the keys identification does not use (friction,
mechanism, limits) are skipped. This module lives with the dataset format because a dataset
records the rig description it was imported with (``meta.json`` key ``rig.parameters``); it
imports nothing from the simulator, so identification and import read rig files without it.

Precedence (:func:`apply_rig_description`): a key given by ``--rig FILE`` wins over the same key
in the dataset's ``meta.json``; a key given by neither is missing, and the step that needs it
names it (:func:`require_rig_value`). The dataset returned records, per key, which was used
(``meta['rig']['parameter_sources']``).

Examples
--------
>>> desc = rig_description_from_mapping({"drive_train": {"flywheel_inertia_kg_m2": 0.02}}, source="my.toml")
>>> desc.values["drive_train.flywheel_inertia_kg_m2"], desc.source
(0.02, 'my.toml')
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dhcvt.datasets.dataset import ENCODER_NAMES, META_FILE, Dataset
from dhcvt.datasets.errors import DatasetError

__all__ = [
    "RIG_KEYS",
    "RigDescription",
    "apply_rig_description",
    "load_rig_description",
    "rig_description_from_mapping",
    "require_rig_value",
]

#: The keys identification reads, dotted as ``section.key`` (top-level keys have no section),
#: with what each is used for. Same names and units as the simulator's rig files.
RIG_KEYS: Mapping[str, str] = {
    "drive_train.flywheel_inertia_kg_m2": "input inertia J_in: coast-down rates → friction torques",
    "drive_train.load_inertia_kg_m2": "load inertia J_load: effective inertia J_in + r²·J_load of coasts at r ≠ 0",
    "drive_train.fixed_hemisphere_inertia_kg_m2": "fixed hemisphere, turns with the load (added to J_load; default 0)",
    "ratio_map.planetary_constant": "X of report eq. 5.1: measured ratio → sphere angle",
    "ratio_map.fixed_ratio": "r_fr of report eq. 5.1: measured ratio → sphere angle",
    "motor_to_sphere.reduction": "nominal motor angle per sphere angle (appendix A.2)",
    "motor_to_sphere.sphere_angle_at_motor_zero_rad": "sphere angle at motor angle 0",
    "drive_torque_limit_Nm": "drive envelope: torque limit (spin-up inertia estimate)",
    "drive_no_load_speed_rad_per_s": "drive envelope: no-load speed (spin-up inertia estimate)",
    "control_period_s": "control period of the log",
}
_ENCODER_KEYS = ("counts_per_rev", "counter_bits")


@dataclass(frozen=True)
class RigDescription:
    """A partial rig description: flat ``section.key`` → value, and where it came from.

    Attributes
    ----------
    values : dict
        Numbers by dotted key (:data:`RIG_KEYS`).
    encoders : dict
        ``{"motor": {"counts_per_rev": 4096, "counter_bits": 16}, ...}`` (partial).
    source : str
        The file (or ``'<dict>'``).
    """

    values: Mapping[str, float] = field(default_factory=dict)
    encoders: Mapping[str, Mapping[str, int]] = field(default_factory=dict)
    source: str = "<dict>"

    def to_parameters(self) -> dict[str, Any]:
        """The nested form recorded in ``meta.json`` ``rig.parameters`` (rig-file layout)."""
        out: dict[str, Any] = {}
        for key, value in self.values.items():
            section, _, name = key.rpartition(".")
            (out.setdefault(section, {}) if section else out)[name] = value
        if self.encoders:
            out["encoders"] = {k: dict(v) for k, v in self.encoders.items()}
        return out


def _number(value: Any, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DatasetError(f"{source}: key '{key}' is {value!r}; expected a finite number")
    if value < 0 or (value == 0 and not key.endswith("fixed_hemisphere_inertia_kg_m2")):
        raise DatasetError(f"{source}: key '{key}' is {value!r}; expected a number > 0")
    return float(value)


def rig_description_from_mapping(doc: Mapping[str, Any], *, source: str = "<dict>") -> RigDescription:
    """Pick the keys of :data:`RIG_KEYS` (and encoder resolutions) out of a rig mapping.

    Unknown keys are skipped (a full rig file is a valid partial one); known keys are checked.

    Raises
    ------
    DatasetError
        A known key that is not a positive finite number (an integer for encoder keys).
    """
    if not isinstance(doc, Mapping):
        raise DatasetError(f"{source}: expected a table of rig parameters, got {type(doc).__name__}")
    values: dict[str, float] = {}
    for key in RIG_KEYS:
        section, _, name = key.rpartition(".")
        table = doc.get(section) if section else doc
        if section and table is not None and not isinstance(table, Mapping):
            raise DatasetError(f"{source}: key '{section}' must be a table, got {type(table).__name__}")
        if isinstance(table, Mapping) and name in table:
            values[key] = _number(table[name], key, source)
    encoders: dict[str, dict[str, int]] = {}
    enc_doc = doc.get("encoders", {})
    if not isinstance(enc_doc, Mapping):
        raise DatasetError(f"{source}: key 'encoders' must be a table, got {type(enc_doc).__name__}")
    for enc_name, table in enc_doc.items():
        if enc_name not in ENCODER_NAMES:
            raise DatasetError(f"{source}: key 'encoders.{enc_name}' unknown; expected one of {list(ENCODER_NAMES)}")
        if not isinstance(table, Mapping):
            raise DatasetError(f"{source}: key 'encoders.{enc_name}' must be a table")
        for k in _ENCODER_KEYS:
            if k in table:
                v = table[k]
                if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                    raise DatasetError(f"{source}: key 'encoders.{enc_name}.{k}' is {v!r}; expected a positive integer")
                if k == "counter_bits" and not 8 <= v <= 62:
                    raise DatasetError(f"{source}: key 'encoders.{enc_name}.counter_bits' is {v}; expected 8…62")
                encoders.setdefault(enc_name, {})[k] = v
    return RigDescription(values, encoders, source)


def load_rig_description(path: str | os.PathLike[str]) -> RigDescription:
    """Read a (partial or full) rig TOML file (module docstring)."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(f"{p}: rig file missing") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{p}: not valid TOML ({exc})") from None
    return rig_description_from_mapping(doc, source=str(p))


def _dataset_values(meta: Mapping[str, Any]) -> RigDescription:
    params = (meta.get("rig") or {}).get("parameters")
    if not isinstance(params, Mapping):
        return RigDescription(source="dataset")
    return rig_description_from_mapping(params, source="dataset meta.json")


def apply_rig_description(ds: Dataset, rig: RigDescription | str | os.PathLike[str] | None) -> Dataset:
    """The dataset with ``rig`` merged into its rig parameters and encoders (``rig`` wins).

    The returned dataset's ``meta['rig']['parameters']`` holds the dataset's own parameters
    overridden by ``rig``; ``meta['rig']['parameter_sources']`` maps every key of
    :data:`RIG_KEYS` (and ``encoders.NAME.KEY``) that has a value to ``'--rig FILE'`` or
    ``'dataset'``. Nothing is written to disk.
    """
    if rig is not None and not isinstance(rig, RigDescription):
        rig = load_rig_description(rig)
    meta = copy.deepcopy(ds.meta)
    rig_meta = meta.setdefault("rig", {})
    params = rig_meta.get("parameters")
    params = dict(copy.deepcopy(params)) if isinstance(params, Mapping) else {}
    own = _dataset_values(ds.meta)
    sources = {k: "dataset" for k in own.values}
    for enc_name, table in (meta.get("encoders") or {}).items():
        for k in _ENCODER_KEYS:
            if k in table:
                sources[f"encoders.{enc_name}.{k}"] = "dataset"
    if rig is not None:
        tag = f"--rig {rig.source}"
        for key, value in rig.values.items():
            section, _, name = key.rpartition(".")
            target = params.setdefault(section, {}) if section else params
            if not isinstance(target, dict):
                target = params[section] = {}
            target[name] = value
            sources[key] = tag
        for enc_name, table in rig.encoders.items():
            enc = meta.setdefault("encoders", {}).setdefault(enc_name, {})
            penc = params.setdefault("encoders", {}).setdefault(enc_name, {})
            for k, v in table.items():
                enc[k] = v
                penc[k] = v
                sources[f"encoders.{enc_name}.{k}"] = tag
        rig_meta["parameters_file"] = rig.source
    rig_meta["parameters"] = params or None
    rig_meta["parameter_sources"] = dict(sorted(sources.items()))
    return dataclasses.replace(ds, meta=meta)


def require_rig_value(ds: Any, key: str, needed_for: str | None = None) -> float:
    """The value of rig key ``key`` (dotted, :data:`RIG_KEYS`) for ``ds``, or a clear error.

    Raises
    ------
    DatasetError
        Naming the key, what needs it and where it can be given.
    """
    desc = _dataset_values(ds.meta)
    if key in desc.values:
        return float(desc.values[key])
    section, _, name = key.rpartition(".")
    where = f"[{section}] {name}" if section else name
    purpose = needed_for or RIG_KEYS.get(key, "")
    raise DatasetError(
        f"{ds.path}: rig key '{key}' missing ({purpose}); expected it in the dataset's {META_FILE} "
        f"rig parameters or in a rig file given with --rig FILE.toml (as `{where} = ...`)"
    )
