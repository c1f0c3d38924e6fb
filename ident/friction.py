"""Friction of the DH-CVT from datasets: the entry point over the three estimators.

:func:`fit_friction` sorts datasets into spin-downs and friction sweeps and returns one
:class:`~dhcvt.ident.friction_result.FrictionResult` (the ``dhcvt-friction`` JSON document);
the public names of the estimator modules are re-exported here:

* input and output friction (report §4.8, §6.2 "decoupled friction models for input and
  output") from the closed-form coast-down J·ω̇ = −C − V·ω fitted to the encoder angle of every
  coast, then C_k = F_c,in + |r_k|·F_c,out, V_k = F_v,in + r_k²·F_v,out over the coasts at their
  measured ratios r_k (:mod:`dhcvt.ident.coast_down`, :mod:`dhcvt.ident.coast_down_model`);
* the inertias J_in, J_load from the drill's spin-ups, τ_drive = J_k·(ω̇ + α_k + β_k·ω)
  (:mod:`dhcvt.ident.spin_up_inertia`);
* the reconfiguration friction F(v) = (τ+(θ) − τ−(θ))/2 from constant-velocity motor sweeps
  (report §2.2.3; :mod:`dhcvt.ident.reconfiguration_sweep`).

All torques are at their own shaft: input at the flywheel, output at the load, reconfiguration
at the motor. Uncertainties come from the fits' covariance, inflated by the Birge ratio
(√χ²_red when > 1), as 95 % intervals.

This module never reads a ``truth_`` column.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from dhcvt.ident.coast_down import (
    MIN_SPEED_DEFAULT_RAD_PER_S,
    coast_down_angle_rad,
    coast_downs_of_dataset,
    fit_coast_down,
    fit_spin_downs,
)
from dhcvt.ident.errors import DatasetError, IdentificationError, InvalidParameterError
from dhcvt.ident.friction_result import (
    CoastDownFit,
    FrictionEstimate,
    FrictionFitWarning,
    FrictionResult,
    InertiaChoice,
    InertiaEstimate,
    RateEstimate,
    SweepLevel,
)
from dhcvt.ident.reconfiguration_sweep import (
    _reconfiguration_levels,
    _sweep_segments,
    fit_friction_sweep,
    windup_travel_rad,
)
from dhcvt.ident.spin_up_inertia import fit_spin_up_inertia

__all__ = [
    "CoastDownFit",
    "FrictionEstimate",
    "FrictionFitWarning",
    "FrictionResult",
    "InertiaEstimate",
    "MIN_SPEED_DEFAULT_RAD_PER_S",
    "SweepLevel",
    "coast_down_angle_rad",
    "fit_coast_down",
    "fit_friction",
    "fit_friction_datasets",
    "fit_friction_sweep",
    "fit_spin_downs",
    "fit_spin_up_inertia",
    "windup_travel_rad",
]


# Entry point for datasets
# --------------------------------------------------------------------------------------------


def fit_friction(
    datasets: Iterable[Any],
    *,
    min_speed_rad_per_s: float = MIN_SPEED_DEFAULT_RAD_PER_S,
    coast_settle_s: float = 0.02,
    sweep_skip_angle_rad: float = 2.0,
    sweep_settle_s: float = 0.2,
    sweep_velocity_tolerance: float = 0.1,
    sweep_bin_width_rad: float = 2.0,
    stribeck: bool = False,
    inertia: str = "auto",
) -> FrictionResult:
    """Input, output and reconfiguration friction from ``spin-down`` and ``friction-sweep`` datasets.

    Parameters
    ----------
    datasets : iterable of ident.dataset.Dataset
        Read with :func:`ident.dataset.read_dataset`; other experiments raise.
    min_speed_rad_per_s : float
        Lowest flywheel speed used in a coast-down fit, rad/s.
    coast_settle_s : float
        Skipped at the start of each coast, s.
    sweep_skip_angle_rad, sweep_settle_s : float
        Skipped at the start of each constant-velocity stretch at least: motor travel (rad) and
        time (s); the detected wind-up of backlash and compliance (:func:`windup_travel_rad`)
        is skipped as well.
    sweep_velocity_tolerance : float
        Samples whose measured motor velocity is off the command by more than this fraction are
        left out.
    sweep_bin_width_rad : float
        Motor-angle bin width for pairing the two directions, rad.
    stribeck : bool
        Fit a Stribeck term to the reconfiguration sweeps (≥ 5 velocities).
    inertia : {'auto', 'rig', 'identified'}
        The inertia that scales the coast-down rates into torques: the rig's (rig file or
        dataset), the one identified from spin-ups with a logged drive torque
        (:func:`fit_spin_up_inertia`), or ``'auto'``: identified where the datasets allow it,
        else the rig's. The result's ``inertia_used`` says which, with the other beside it.
        Without any inertia the input friction is given per unit inertia (``input_per_inertia``).

    Returns
    -------
    FrictionResult

    Raises
    ------
    IdentificationError
        ``inertia='identified'`` without a spin-up with a logged drive torque to identify it.
    """
    datasets = list(datasets)
    if not datasets:
        raise InvalidParameterError("fit_friction: no dataset given")
    if inertia not in ("auto", "rig", "identified"):
        raise InvalidParameterError(f"fit_friction: inertia is {inertia!r}; expected 'auto', 'rig' or 'identified'")
    coasts: list[CoastDownFit] = []
    segs: list[tuple[float, np.ndarray, np.ndarray]] = []
    sources = []
    for ds in datasets:
        sources.append(str(ds.path))
        if ds.experiment == "spin-down":
            coasts += coast_downs_of_dataset(ds, min_speed_rad_per_s=min_speed_rad_per_s, settle_s=coast_settle_s)
        elif ds.experiment == "friction-sweep":
            segs += _sweep_segments(
                ds, skip_angle_rad=sweep_skip_angle_rad, settle_s=sweep_settle_s,
                velocity_tolerance=sweep_velocity_tolerance,
            )
        else:
            raise DatasetError(
                f"{ds.path}/meta.json: experiment {ds.experiment!r}; expected 'spin-down' or 'friction-sweep'"
            )
    inp = out = rec = None
    identified: InertiaEstimate | None = None
    choice: InertiaChoice | None = None
    per_inertia: RateEstimate | None = None
    levels: list[SweepLevel] = []
    gravity: list[tuple[float, float]] = []
    if any(ds.experiment == "spin-down" for ds in datasets):
        if not coasts:
            raise IdentificationError(
                f"no coast-down above {min_speed_rad_per_s} rad/s found in the spin-down datasets "
                "(the plan's phase_index 3 rows, or, without plan markers, stretches with the drive "
                "torque off and the flywheel decelerating)"
            )
        spin_downs = [ds for ds in datasets if ds.experiment == "spin-down"]
        identified = fit_spin_up_inertia(spin_downs, coasts)
        coasts, choice = _scale_coasts(coasts, spin_downs, identified, inertia)
        if choice.source == "none":
            per_inertia = _rates(coasts)
        else:
            inp, out = fit_spin_downs(coasts)
    if any(ds.experiment == "friction-sweep" for ds in datasets):
        levels, gravity = _reconfiguration_levels(segs, sweep_bin_width_rad)
        rec = fit_friction_sweep(levels, stribeck=stribeck)
    return FrictionResult(
        input=inp,
        output=out,
        reconfiguration=rec,
        coast_downs=tuple(coasts),
        sweep_levels=tuple(levels),
        gravity_residual=tuple(gravity),
        sources=tuple(sources),
        inertia=identified,
        inertia_used=choice,
        input_per_inertia=per_inertia,
    )


def _scale_coasts(
    coasts: list[CoastDownFit], datasets: list[Any], identified: InertiaEstimate | None, mode: str
) -> tuple[list[CoastDownFit], InertiaChoice]:
    """The coasts with the inertia ``mode`` chooses (:func:`fit_friction`), and the choice."""
    from dhcvt.datasets.rig_description import require_rig_value

    rig_j: dict[str, float] = {}
    for ds in datasets:
        try:
            rig_j[str(ds.path)] = require_rig_value(ds, "drive_train.flywheel_inertia_kg_m2")
        except DatasetError:
            pass
    rig_value = next(iter(rig_j.values()), None)
    id_value = None if identified is None else identified.input_inertia_kg_m2
    if mode == "identified" and identified is None:
        raise IdentificationError(
            "--inertia identified: no spin-up with a logged drive torque ('drive_torque_Nm') and a coast at the "
            "same ratio to identify the inertia from; use --inertia rig with drive_train.flywheel_inertia_kg_m2"
        )
    if identified is not None and mode != "rig":
        reason = "identified from spin-ups with the logged drive torque" + (
            " (--inertia identified)" if mode == "identified" else " (default where spin-ups allow it)")
        scaled = []
        for c in coasts:
            j_load = identified.load_inertia_kg_m2
            if j_load is None:  # the load side from the rig, where the rig gave it
                j_rig = rig_j.get(c.source)
                j_load_term = 0.0 if j_rig is None or c.inertia_kg_m2 is None else c.inertia_kg_m2 - j_rig
            else:
                j_load_term = c.ratio * c.ratio * j_load
            scaled.append(dataclasses.replace(c, inertia_kg_m2=identified.input_inertia_kg_m2 + j_load_term))
        return scaled, InertiaChoice("identified", id_value, rig_value, id_value, reason)
    if all(c.inertia_kg_m2 is None for c in coasts):
        if mode == "rig":
            raise DatasetError(
                f"{datasets[0].path}: rig key 'drive_train.flywheel_inertia_kg_m2' missing (--inertia rig: coast-down "
                "rates → input friction torques); expected it in the dataset's meta.json rig parameters or in a rig "
                "file given with --rig FILE.toml (as `[drive_train] flywheel_inertia_kg_m2 = ...`)")
        return coasts, InertiaChoice(
            "none", None, None, id_value,
            "no flywheel inertia in the rig file or dataset and no spin-up with a logged drive torque: "
            "only F_c/J and F_v/J are identified")
    reason = "rig file or dataset (--inertia rig)" if mode == "rig" else (
        "rig file or dataset: no spin-up with a logged drive torque to identify it from")
    return coasts, InertiaChoice("rig", rig_value, rig_value, id_value, reason)


def _rates(coasts: list[CoastDownFit]) -> RateEstimate:
    """F_c/J and F_v/J over coasts without an inertia (WLS of :func:`fit_spin_downs` at J = 1)."""
    unit = [dataclasses.replace(c, inertia_kg_m2=1.0) for c in coasts]
    est, _ = fit_spin_downs(unit)
    return RateEstimate(est.coulomb_torque_Nm, est.viscous_Nm_s_per_rad, est.coulomb_ci95, est.viscous_ci95,
                        est.n_points)


def fit_friction_datasets(
    paths: Iterable[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    figures: bool = True,
    rig: str | os.PathLike[str] | None = None,
    **options: Any,
) -> tuple[FrictionResult, dict[str, Any]]:
    """Read datasets (without their ``truth_`` columns), fit them, write the friction JSON.

    The document is :meth:`FrictionResult.to_json_dict` plus ``warnings`` (the fit's warnings,
    which are also re-issued), ``rig`` (the ``--rig`` file and, per dataset, which source gave
    each rig key: :func:`dhcvt.datasets.rig_description.apply_rig_description`), ``segments``
    (the coasts and spin-ups found, :mod:`dhcvt.ident.segments`) and, with ``figures``,
    ``figures`` (paths saved next to ``out`` by
    :func:`ident.friction_figures.save_friction_figures`).

    Parameters
    ----------
    paths : iterable of path-like
        ``spin-down`` and ``friction-sweep`` dataset directories.
    rig : path-like, optional
        Partial rig file (inertias, encoders); its keys win over the datasets' own.
    out : path-like
        JSON document to write (atomically: temporary file, then rename).
    figures : bool
        Save the figures.
    **options
        Passed to :func:`fit_friction`.

    Returns
    -------
    (FrictionResult, dict)
        The result and the document written.
    """
    import json

    from dhcvt.datasets.dataset import read_dataset
    from dhcvt.datasets.rig_description import apply_rig_description, load_rig_description
    from dhcvt.ident.segments import segments_of_dataset

    description = load_rig_description(rig) if rig is not None else None
    datasets = [apply_rig_description(read_dataset(p).without_truth(), description) for p in paths]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = fit_friction(datasets, **options)
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    doc = result.to_json_dict()
    doc["warnings"] = [str(w.message) for w in caught]
    doc["rig"] = {
        "file": None if rig is None else os.fspath(rig),
        "sources": {str(ds.path): ds.meta["rig"]["parameter_sources"] for ds in datasets},
    }
    doc["segments"] = {
        str(ds.path): [s.to_dict() for s in segments_of_dataset(ds, **(
            {"min_speed_rad_per_s": options["min_speed_rad_per_s"]} if "min_speed_rad_per_s" in options else {}))]
        for ds in datasets
    }
    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    if figures:
        from dhcvt.ident.friction_figures import save_friction_figures

        doc["figures"] = save_friction_figures(result, target, datasets)
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2, allow_nan=True) + "\n", encoding="utf-8")
    os.replace(tmp, target)
    return result, doc

