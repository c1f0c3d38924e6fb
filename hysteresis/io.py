"""The compensator document: a versioned JSON file holding a fitted model and its inverse.

Schema ``dhcvt.hysteresis-compensator``, versions 1 to 3 (every key required unless marked)::

    {
      "schema": "dhcvt.hysteresis-compensator",
      "schema_version": 1 | 2 | 3,
      "model":   {"type": "prandtl-ishlinskii" | "modified-prandtl-ishlinskii"      # version 1
                        | "generalized-prandtl-ishlinskii" | "krasnoselskii-pokrovskii",  # version 2
                  "parameters": {...}},             # the parameter class's to_dict()
      "inverse": {"type": "analytic", "parameters": {...}}      # inverse PI (classical PI, or
                                                                # generalized PI with symmetric
                                                                # envelopes: then in play units)
               | {"type": "bracketing", "tolerance": float},   # output units
      "input":  {"name": "motor_angle_rad", "unit": "rad"},
      "output": {"name": "sphere_angle_rad", "unit": "rad"},
      "valid_input_range": [low, high],                        # input units
      "initial_state": "settled",                # optional, version 3; absent means "virgin"
      "fit_metrics": {...} | null,                             # FitMetrics.to_dict()
      "provenance": {"sources": [{"path": str, "sha256": str}, ...],
                     "software": "dhcvt", "software_version": str,
                     "created_utc": "YYYY-MM-DDTHH:MM:SSZ", ...}   # extra keys kept
    }

Version 2 only adds the two model types; version 3 only adds ``initial_state``, the state every
experiment starts from when the model is run (:mod:`hysteresis.experiments`; written only when
it is not the virgin state). A document is written with the lowest version that holds it (a
classical or modified PI document fitted from virgin states stays version 1, readable by older
dhcvt), and a document naming a model type or key of a later version is rejected.

Floats are written with Python's shortest round-trip repr, so a saved and reloaded model gives
bit-identical outputs. :func:`load_compensator` rejects unknown schemas and versions, missing
or mistyped fields, non-finite numbers, non-invertible models and an analytic inverse that does
not match its forward model, with a :class:`CompensatorFormatError` naming the key.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dhcvt.hysteresis.errors import (
    CompensatorFormatError,
    InvalidParameterError,
    NotInvertibleError,
)
from dhcvt.hysteresis.experiments import (
    START_STATES,
    check_start_state,
    experiment_bounds,
    start_state,
)
from dhcvt.hysteresis.inverse import (
    BracketingInverse,
    Compensator,
    InverseGeneralizedPI,
    InverseModel,
    InversePrandtlIshlinskii,
)
from dhcvt.hysteresis.metrics import FitMetrics
from dhcvt.hysteresis.model_types import parameters_from_dict
from dhcvt.hysteresis.parameters import ModifiedPIParameters, PIParameters, as_state
from dhcvt.hysteresis.play import _as_signal

from .generalized_parameters import GeneralizedPIParameters
from .preisach_parameters import KPParameters

__all__ = ["SCHEMA", "SCHEMA_VERSION", "CompensatorDocument", "save_compensator", "load_compensator", "document_from_dict"]

SCHEMA = "dhcvt.hysteresis-compensator"
SCHEMA_VERSION = 3
SUPPORTED_VERSIONS = (1, 2, 3)
#: lowest schema version that holds a non-virgin ``initial_state``
_INITIAL_STATE_VERSION = 3
#: lowest schema version that holds each model type
_MODEL_VERSION = {
    PIParameters.model_type: 1,
    ModifiedPIParameters.model_type: 1,
    GeneralizedPIParameters.model_type: 2,
    KPParameters.model_type: 2,
}
_FORWARD_TYPES = (PIParameters, ModifiedPIParameters, GeneralizedPIParameters, KPParameters)
_INVERSE_TYPES = (InversePrandtlIshlinskii, InverseGeneralizedPI, BracketingInverse)
_TOP_KEYS = ("schema", "schema_version", "model", "inverse", "input", "output", "valid_input_range", "fit_metrics", "provenance")


def _software_version() -> str:
    try:
        from importlib.metadata import version

        return version("dhcvt")
    except Exception:  # noqa: BLE001 - metadata missing in a source checkout
        return "unknown"


@dataclass(frozen=True)
class CompensatorDocument:
    """A loaded (or just saved) compensator document.

    Attributes
    ----------
    model : PIParameters or ModifiedPIParameters
        Forward model input → output.
    inverse : InversePrandtlIshlinskii or BracketingInverse
        Its inverse, clamped to ``valid_input_range``.
    input_name, input_unit, output_name, output_unit : str
    valid_input_range : tuple of float
    fit_metrics : FitMetrics or None
    provenance : dict
        Sources with checksums, software version, creation time, extra keys.
    initial_state : {'virgin', 'settled'}
        The state every experiment starts from when the model is run
        (:mod:`hysteresis.experiments`).
    """

    model: PIParameters | ModifiedPIParameters | GeneralizedPIParameters | KPParameters
    inverse: InverseModel
    input_name: str
    input_unit: str
    output_name: str
    output_unit: str
    valid_input_range: tuple[float, float]
    fit_metrics: FitMetrics | None
    provenance: dict[str, Any] = field(default_factory=dict)
    initial_state: str = "virgin"

    def compensator(self, initial_input: float | None = None) -> Compensator:
        """Streaming compensator (output target → input command)."""
        return self.inverse.compensator(initial_input=initial_input)

    def predict(
        self, u: np.ndarray, initial_state: np.ndarray | None = None, *, record_starts: Sequence[int] = ()
    ) -> np.ndarray:
        """Forward model output for input ``u``.

        Every experiment (the first, and one more at each of ``record_starts``) starts from
        the document's ``initial_state`` at its first input; ``initial_state`` given (an
        array of play outputs) replaces the first experiment's.
        """
        u_arr = _as_signal(u, "u")
        if u_arr.size == 0:
            return np.zeros(0)
        parts = []
        for a, e in experiment_bounds(u_arr.size, sorted(int(i) for i in record_starts)):
            if a == 0 and initial_state is not None:
                z = as_state(self.model, initial_state)
            else:
                z = start_state(self.model, u_arr[a:e], self.initial_state)
            parts.append(self.model.evaluate(u_arr[a:e], z))
        return np.concatenate(parts)

    def predict_inverse(self, targets: np.ndarray, initial_state: np.ndarray | None = None) -> np.ndarray:
        """Inverse (compensator) commands for ``targets``; see the inverse's ``predict``."""
        return self.inverse.predict(targets, initial_state=initial_state)

    def to_dict(self) -> dict[str, Any]:
        """The JSON document as a dict."""
        if isinstance(self.inverse, (InversePrandtlIshlinskii, InverseGeneralizedPI)):
            inv: dict[str, Any] = {"type": "analytic", "parameters": self.inverse.parameters.to_dict()}
        else:
            inv = {"type": "bracketing", "tolerance": self.inverse.tolerance}
        version = _MODEL_VERSION[self.model.model_type]
        extra: dict[str, Any] = {}
        if self.initial_state != "virgin":
            version = max(version, _INITIAL_STATE_VERSION)
            extra["initial_state"] = self.initial_state
        return {
            "schema": SCHEMA,
            "schema_version": version,
            "model": {"type": self.model.model_type, "parameters": self.model.to_dict()},
            "inverse": inv,
            "input": {"name": self.input_name, "unit": self.input_unit},
            "output": {"name": self.output_name, "unit": self.output_unit},
            "valid_input_range": list(self.valid_input_range),
            "fit_metrics": None if self.fit_metrics is None else self.fit_metrics.to_dict(),
            "provenance": json.loads(json.dumps(self.provenance)),
            **extra,
        }


def _forward_of(model: object) -> tuple[Any, Any]:
    """(forward parameters, estimator or None) from an estimator, parameters or inverse."""
    if isinstance(model, _FORWARD_TYPES):
        return model, None
    if isinstance(model, _INVERSE_TYPES):
        return model.forward, None
    params = getattr(model, "parameters_", None)
    if isinstance(params, _FORWARD_TYPES):
        return params, model
    raise InvalidParameterError(
        "model: expected a fitted estimator of this package (PrandtlIshlinskii, ModifiedPrandtlIshlinskii, "
        "GeneralizedPrandtlIshlinskii, KrasnoselskiiPokrovskii), its parameters or an inverse, "
        f"got {type(model).__name__}"
    )


def save_compensator(
    path: str | os.PathLike[str],
    model: object,
    *,
    input_name: str,
    input_unit: str,
    output_name: str,
    output_unit: str,
    valid_input_range: tuple[float, float] | None = None,
    fit_metrics: FitMetrics | Mapping[str, Any] | None = None,
    provenance: Mapping[str, Any] | None = None,
    tolerance: float | None = None,
    initial_state: str = "virgin",
) -> CompensatorDocument:
    """Write a fitted model and its inverse as a versioned JSON document.

    Parameters
    ----------
    path : path-like
        File to write (overwritten; written to a temporary file first, then renamed).
    model : estimator, parameters or inverse
        A fitted estimator of this package, bare parameters, or an inverse. The inverse
        written is the analytic one for a classical PI and a generalized PI with symmetric
        envelopes, the bracketing one otherwise (an inverse given is written as it is).
    input_name, input_unit, output_name, output_unit : str
        E.g. ``"motor_angle_rad", "rad", "sphere_angle_rad", "rad"``.
    valid_input_range : (float, float), optional
        Commands are clamped to it (input units). Default: the estimator's fit input range
        (required for bare parameters).
    fit_metrics : FitMetrics or dict, optional
        Default: the estimator's ``fit_metrics_``.
    provenance : mapping, optional
        ``{"sources": [{"path": ..., "sha256": ...}], ...}``: where the data came from and
        their checksums, plus any extra JSON-able keys. ``software``, ``software_version`` and
        ``created_utc`` are filled in unless given.
    tolerance : float, optional
        Output tolerance of a bracketing inverse (output units); default
        1e-12 × output span.
    initial_state : {'virgin', 'settled'}
        The state every experiment starts from when the model is run, as it was fitted
        (:mod:`hysteresis.experiments`).

    Returns
    -------
    CompensatorDocument
        What was written (as :func:`load_compensator` would return it).
    """
    forward, estimator = _forward_of(model)
    if valid_input_range is None:
        if estimator is None:
            if isinstance(model, _INVERSE_TYPES):
                valid_input_range = model.valid_input_range
            else:
                raise InvalidParameterError("valid_input_range: required when saving bare parameters")
        else:
            valid_input_range = estimator.input_range_
    if fit_metrics is None and estimator is not None:
        fit_metrics = getattr(estimator, "fit_metrics_", None)
    if isinstance(fit_metrics, Mapping):
        fit_metrics = FitMetrics.from_dict(dict(fit_metrics))
    for name, value in (("input_name", input_name), ("input_unit", input_unit), ("output_name", output_name), ("output_unit", output_unit)):
        if not isinstance(value, str) or not value:
            raise InvalidParameterError(f"{name}: expected a non-empty string, got {value!r}")
    prov: dict[str, Any] = dict(provenance or {})
    prov.setdefault("sources", [])
    prov.setdefault("software", "dhcvt")
    prov.setdefault("software_version", _software_version())
    prov.setdefault("created_utc", _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))
    if isinstance(model, _INVERSE_TYPES) and tuple(model.valid_input_range) == tuple(valid_input_range):
        inverse: InverseModel = model  # the inverse given (e.g. a bracketing inverse of a symmetric GPI)
    elif isinstance(forward, PIParameters):
        inverse = InversePrandtlIshlinskii.from_forward(forward, valid_input_range)
    elif isinstance(forward, GeneralizedPIParameters) and forward.symmetric:
        inverse = InverseGeneralizedPI.from_forward(forward, valid_input_range)
    else:
        inverse = BracketingInverse.from_forward(forward, valid_input_range, tolerance)
    doc = CompensatorDocument(
        model=forward,
        inverse=inverse,
        input_name=input_name,
        input_unit=input_unit,
        output_name=output_name,
        output_unit=output_unit,
        valid_input_range=inverse.valid_input_range,
        fit_metrics=fit_metrics,
        provenance=prov,
        initial_state=check_start_state(initial_state, "initial_state"),
    )
    try:
        text = json.dumps(doc.to_dict(), indent=2, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"compensator document for {os.fspath(path)}: not JSON-serialisable ({exc})") from exc
    target = os.fspath(path)
    tmp = target + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text + "\n")
    os.replace(tmp, target)
    return doc


def load_compensator(path: str | os.PathLike[str]) -> CompensatorDocument:
    """Read and validate a compensator document written by :func:`save_compensator`.

    Raises
    ------
    CompensatorFormatError
        Not JSON, unknown schema or version, a missing or mistyped key, non-finite numbers,
        a non-invertible model, or an analytic inverse inconsistent with the model. The
        message names the file and the key.
    """
    where = os.fspath(path)
    try:
        with open(where, encoding="utf-8") as fh:
            data = json.load(fh, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise CompensatorFormatError(f"{where}: not valid JSON ({exc})") from exc
    except _NonFinite as exc:
        raise CompensatorFormatError(f"{where}: non-finite number {exc.args[0]} in the document; expected finite values") from None
    return document_from_dict(data, where=where)


class _NonFinite(Exception):
    pass


def _reject_constant(name: str) -> float:
    raise _NonFinite(name)


def _need(d: Mapping[str, Any], key: str, kind: type | tuple[type, ...], where: str, ctx: str) -> Any:
    if not isinstance(d, Mapping):
        raise CompensatorFormatError(f"{where}: '{ctx}' must be an object, got {type(d).__name__}")
    if key not in d:
        raise CompensatorFormatError(f"{where}: key '{ctx + '.' if ctx else ''}{key}' missing")
    value = d[key]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise CompensatorFormatError(
            f"{where}: key '{ctx + '.' if ctx else ''}{key}' has type {type(value).__name__}; expected {names}"
        )
    return value


def document_from_dict(data: Any, *, where: str = "<compensator>") -> CompensatorDocument:
    """Validate a document dict (see the module docstring) and build the document."""
    if not isinstance(data, Mapping):
        raise CompensatorFormatError(f"{where}: expected a JSON object at top level, got {type(data).__name__}")
    schema = _need(data, "schema", str, where, "")
    if schema != SCHEMA:
        raise CompensatorFormatError(f"{where}: schema {schema!r} unknown; expected {SCHEMA!r}")
    version = _need(data, "schema_version", int, where, "")
    if version not in SUPPORTED_VERSIONS:
        raise CompensatorFormatError(
            f"{where}: schema_version {version!r} not supported; this software reads versions {list(SUPPORTED_VERSIONS)}"
        )
    for key in _TOP_KEYS:
        if key not in data:
            raise CompensatorFormatError(f"{where}: key '{key}' missing")
    model_d = _need(data, "model", Mapping, where, "")
    model_type = _need(model_d, "type", str, where, "model")
    params_d = _need(model_d, "parameters", Mapping, where, "model")
    if model_type in _MODEL_VERSION and _MODEL_VERSION[model_type] > version:
        raise CompensatorFormatError(
            f"{where}: model type {model_type!r} needs schema_version >= {_MODEL_VERSION[model_type]}, "
            f"the document says {version}"
        )
    try:
        model = parameters_from_dict(model_type, dict(params_d))
    except (TypeError, InvalidParameterError) as exc:
        raise CompensatorFormatError(f"{where}: 'model.parameters' invalid for type {model_type!r}: {exc}") from exc
    vr = _need(data, "valid_input_range", list, where, "")
    if len(vr) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in vr) or not vr[0] < vr[1]:
        raise CompensatorFormatError(f"{where}: 'valid_input_range' must be [low, high] finite with low < high, got {vr!r}")
    valid = (float(vr[0]), float(vr[1]))
    inv_d = _need(data, "inverse", Mapping, where, "")
    inv_type = _need(inv_d, "type", str, where, "inverse")
    try:
        if inv_type == "analytic":
            if not (isinstance(model, PIParameters) or (isinstance(model, GeneralizedPIParameters) and model.symmetric)):
                raise CompensatorFormatError(
                    f"{where}: 'inverse.type' 'analytic' needs a classical PI model or a generalized PI with "
                    f"symmetric envelopes, got {model_type!r}"
                )
            inv_params = PIParameters.from_dict(dict(_need(inv_d, "parameters", Mapping, where, "inverse")))
            expected = model.inverse_parameters()
            if len(inv_params.weights) != len(expected.weights) or not (
                np.allclose(inv_params.thresholds, expected.thresholds, rtol=1e-9, atol=1e-12)
                and np.allclose(inv_params.weights, expected.weights, rtol=1e-9, atol=1e-12)
                and math.isclose(inv_params.offset, expected.offset, rel_tol=1e-9, abs_tol=1e-12)
            ):
                raise CompensatorFormatError(
                    f"{where}: 'inverse.parameters' do not match the analytic inverse of 'model.parameters' "
                    "(edited by hand?); expected the inverse computed from the model"
                )
            if isinstance(model, PIParameters):
                inverse: InverseModel = InversePrandtlIshlinskii(forward=model, parameters=inv_params, valid_input_range=valid)
            else:
                inverse = InverseGeneralizedPI(forward=model, parameters=inv_params, valid_input_range=valid)
        elif inv_type == "bracketing":
            tol = _need(inv_d, "tolerance", (int, float), where, "inverse")
            if not (math.isfinite(tol) and tol > 0):
                raise CompensatorFormatError(f"{where}: 'inverse.tolerance' must be finite and > 0, got {tol!r}")
            inverse = BracketingInverse(forward=model, valid_input_range=valid, tolerance=float(tol))
        else:
            raise CompensatorFormatError(f"{where}: 'inverse.type' {inv_type!r} unknown; expected 'analytic' or 'bracketing'")
    except NotInvertibleError as exc:
        raise CompensatorFormatError(f"{where}: 'model.parameters' not invertible: {exc}") from exc
    except (TypeError, InvalidParameterError) as exc:
        raise CompensatorFormatError(f"{where}: 'inverse' invalid: {exc}") from exc
    io_names = {}
    for side in ("input", "output"):
        d = _need(data, side, Mapping, where, "")
        io_names[side] = (_need(d, "name", str, where, side), _need(d, "unit", str, where, side))
    fm_d = data["fit_metrics"]
    fm = None
    if fm_d is not None:
        if not isinstance(fm_d, Mapping):
            raise CompensatorFormatError(f"{where}: 'fit_metrics' must be an object or null")
        try:
            fm = FitMetrics.from_dict(dict(fm_d))
        except (TypeError, InvalidParameterError) as exc:
            raise CompensatorFormatError(f"{where}: 'fit_metrics' invalid: {exc}") from exc
    prov = _need(data, "provenance", Mapping, where, "")
    sources = _need(prov, "sources", list, where, "provenance")
    for i, src in enumerate(sources):
        _need(src, "path", str, where, f"provenance.sources[{i}]")
        _need(src, "sha256", str, where, f"provenance.sources[{i}]")
    _need(prov, "software_version", str, where, "provenance")
    _need(prov, "created_utc", str, where, "provenance")
    initial_state = "virgin"
    if "initial_state" in data:
        initial_state = _need(data, "initial_state", str, where, "")
        if version < _INITIAL_STATE_VERSION:
            raise CompensatorFormatError(
                f"{where}: key 'initial_state' needs schema_version >= {_INITIAL_STATE_VERSION}, the document says {version}"
            )
        if initial_state not in START_STATES:
            raise CompensatorFormatError(
                f"{where}: 'initial_state' {initial_state!r} unknown; expected one of {list(START_STATES)}"
            )
    return CompensatorDocument(
        model=model,
        inverse=inverse,
        input_name=io_names["input"][0],
        input_unit=io_names["input"][1],
        output_name=io_names["output"][0],
        output_unit=io_names["output"][1],
        valid_input_range=valid,
        fit_metrics=fm,
        provenance=json.loads(json.dumps(dict(prov))),
        initial_state=initial_state,
    )
