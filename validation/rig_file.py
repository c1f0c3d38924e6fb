"""Rig parameter files written back: dotted keys, replaced values and TOML text with comments.

The shipped rig files (``acquisition/rigs/*.toml``) are read by
:func:`dhcvt.acquisition.rig_params.load_rig_params`; this module is their writer. A value is
addressed by its dotted key, as in the files: ``input_friction.coulomb_torque_Nm``,
``reconfiguration.gearbox_backlash_rad``, ``control_period_s``.

Examples
--------
>>> from dhcvt.acquisition.rig_params import load_rig_params
>>> p = load_rig_params("as-built")
>>> rig_value(p, "reconfiguration.gearbox_backlash_rad")
0.03
>>> q = replace_rig_values(p, {"reconfiguration.gearbox_backlash_rad": 0.036})
>>> rig_value(q, "reconfiguration.gearbox_backlash_rad")
0.036
>>> import tomllib
>>> tomllib.loads(rig_toml_text(q))["reconfiguration"]["gearbox_backlash_rad"]
0.036
>>> rig_value(p, "reconfiguration.backlash")
Traceback (most recent call last):
...
dhcvt.acquisition.errors.RigParameterError: rig key 'reconfiguration.backlash' unknown; expected one of the numeric keys of table 'reconfiguration' (e.g. 'reconfiguration.gearbox_backlash_rad')
"""

from __future__ import annotations

import difflib
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dhcvt.acquisition.errors import RigParameterError
from dhcvt.acquisition.rig_params import RigParams

__all__ = ["numeric_rig_keys", "replace_rig_values", "rig_toml_text", "rig_value", "write_rig_toml"]

#: Tables of a rig file, in the order the shipped files list them.
_TABLES = ("drive_train", "input_friction", "output_friction", "reconfiguration", "ratio_map", "motor_to_sphere")


def numeric_rig_keys(params: RigParams) -> tuple[str, ...]:
    """Every dotted key of a float value (the keys a calibration or a tolerance can address)."""
    d = params.to_dict()
    keys = [k for k, v in d.items() if isinstance(v, float)]
    for table in _TABLES:
        keys += [f"{table}.{k}" for k, v in d[table].items() if isinstance(v, float)]
    return tuple(keys)


def _locate(d: dict[str, Any], key: str) -> tuple[dict[str, Any], str]:
    parts = key.split(".")
    if len(parts) == 1:
        table, name = d, parts[0]
        where = "the top level"
        example = "control_period_s"
    elif len(parts) == 2 and parts[0] in _TABLES:
        table, name = d[parts[0]], parts[1]
        where = f"table '{parts[0]}'"
        numeric = [f"{parts[0]}.{k}" for k, v in table.items() if isinstance(v, float)]
        close = difflib.get_close_matches(key, numeric, n=1, cutoff=0.0)
        example = close[0] if close else numeric[0]
    else:
        raise RigParameterError(
            f"rig key {key!r} unknown; expected 'KEY' or 'TABLE.KEY' with TABLE one of {list(_TABLES)}"
        )
    if name not in table or isinstance(table[name], bool) or not isinstance(table[name], float):
        raise RigParameterError(
            f"rig key {key!r} unknown; expected one of the numeric keys of {where} (e.g. {example!r})"
        )
    return table, name


def rig_value(params: RigParams, key: str) -> float:
    """The float value at dotted ``key``; :class:`RigParameterError` names an unknown key."""
    table, name = _locate(params.to_dict(), key)
    return float(table[name])


def replace_rig_values(params: RigParams, values: Mapping[str, float], *, name: str | None = None,
                       description: str | None = None) -> RigParams:
    """A copy of ``params`` with the dotted keys of ``values`` replaced (validated as on loading)."""
    d = params.to_dict()
    for key, value in values.items():
        table, k = _locate(d, key)
        v = float(value)
        if not math.isfinite(v):
            raise RigParameterError(f"rig key {key!r}: value must be finite, got {value!r}")
        table[k] = v
    if name is not None:
        d["name"] = name
    if description is not None:
        d["description"] = description
    return RigParams.from_dict(d, source=f"rig {d['name']!r}")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise RigParameterError(f"rig value {v!r} cannot be written: rig files hold finite numbers")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    raise RigParameterError(f"rig value {v!r} of type {type(v).__name__} cannot be written to a rig file")


def _line(key: str, value: Any, comment: str | None) -> str:
    text = f"{key} = {_toml_value(value)}"
    if comment:
        text = text.ljust(48) + "  # " + " ".join(comment.split())
    return text


def rig_toml_text(params: RigParams, *, header: str = "", comments: Mapping[str, str] | None = None) -> str:
    """A complete rig file for ``params`` (same layout as the shipped ones).

    Parameters
    ----------
    header : str
        Comment lines put at the top (``#`` is added).
    comments : mapping, optional
        Dotted key → comment written at the end of that key's line (where the value came from).
    """
    comments = dict(comments or {})
    d = params.to_dict()
    lines = [f"# {ln}".rstrip() for ln in header.splitlines()] if header else []
    if lines:
        lines.append("")
    for key, value in d.items():
        if key in _TABLES or key == "encoders":
            continue
        lines.append(_line(key, value, comments.get(key)))
    for table in _TABLES:
        lines += ["", f"[{table}]"]
        lines += [_line(k, v, comments.get(f"{table}.{k}")) for k, v in d[table].items()]
    for enc, spec in d["encoders"].items():
        lines += ["", f"[encoders.{enc}]"]
        lines += [_line(k, v, None) for k, v in spec.items()]
    return "\n".join(lines) + "\n"


def write_rig_toml(path: str | os.PathLike[str], params: RigParams, *, header: str = "",
                   comments: Mapping[str, str] | None = None) -> str:
    """Write :func:`rig_toml_text` atomically (temporary file, then rename); returns the path."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text(rig_toml_text(params, header=header, comments=comments), encoding="utf-8")
    os.replace(tmp, target)
    return str(target)
