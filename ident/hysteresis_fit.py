"""Hysteresis identification from rig datasets: motor angle ↦ measured sphere angle.

The static hysteresis of report §5.4 (exp. 3, figs. 5.12–5.13) sits between the reconfiguration
motor angle (what the ratio controller servoes on) and the sphere angle (what sets the ratio).
Neither side needs a truth channel:

* motor angle θ_m from the motor encoder counts (unwrapped, ``2π·counts/counts_per_rev``);
* sphere angle φ from the experimental ratio r = Δθ_load/Δθ_flywheel (report eq. 5.2, over a
  short centred window, :func:`ident.ratio.experimental_ratio`) through the inverse of eq. 5.1,
  where the flywheel turns fast enough (:data:`ident.ratio.MIN_FLYWHEEL_SPEED_RAD_PER_S`).

Continuous records (``sweep``, ``minor-loops``, ``ratio-test``) give one pair per kept sample,
decimated to ``decimate_s``; ``staircase`` records give one static pair per settled level
(:func:`ident.ratio.staircase_steady_states`). Records are independent: each starts from the model's virgin
state (``record_starts``), as each run starts with the mechanism at rest where the plan's soft
initialisation begins, and the ratio controller resets its compensator there too. The type and
order of the model are chosen by :func:`hysteresis.select_model` on a held-out record: the last
dataset given, unless ``holdout`` names one. Given a single dataset, the tail of its record
(:data:`SINGLE_LOG_HOLDOUT_FRACTION` of the pairs, contiguous, predicted from the model state the
fitted part left) is held out instead.

Logs without the plan's markers (imported ones) work the same way: the staircase levels are the
steps of the motor reference found from the signal (:mod:`dhcvt.ident.segments`), and the ratio
map comes from the dataset's rig parameters or a ``--rig`` file
(:func:`dhcvt.datasets.rig_description.apply_rig_description`).

Examples
--------
Typical use (datasets recorded with ``dhcvt acquire minor-loops`` and ``dhcvt acquire sweep``)::

    result = fit_hysteresis_datasets(["runs/minor-loops", "runs/sweep"], "comp.json")
    result.selection.reason, result.holdout_metrics["rmse_rad"]
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dhcvt import hysteresis
from dhcvt.datasets.dataset import Dataset, read_dataset
from dhcvt.ident.encoder import counts_to_angle_rad
from dhcvt.ident.errors import IdentificationError, InvalidParameterError
from dhcvt.ident.ratio import (
    experimental_ratio,
    measured_sphere_angle_rad,
    ratio_map_of_dataset,
    staircase_steady_states,
)

__all__ = [
    "CONTINUOUS_EXPERIMENTS",
    "SINGLE_LOG_HOLDOUT_FRACTION",
    "HysteresisFitResult",
    "HysteresisRecord",
    "fit_hysteresis_datasets",
    "hysteresis_record",
]

#: Experiments whose samples are used as a continuous input/output record.
CONTINUOUS_EXPERIMENTS = ("sweep", "minor-loops", "ratio-test")
#: Experiments reduced to one static point per settled level.
STEADY_EXPERIMENTS = ("staircase",)
#: Fraction of a single dataset's pairs held out (its tail) for the model choice.
SINGLE_LOG_HOLDOUT_FRACTION = 0.3


@dataclass(frozen=True)
class HysteresisRecord:
    """Motor angle ↦ measured sphere angle pairs from one dataset.

    Attributes
    ----------
    source : str
        Dataset directory.
    data_sha256 : str | None
        Checksum of its ``data.csv`` (from ``meta.json``).
    experiment : str
        Plan name.
    t_s, motor_angle_rad, sphere_angle_rad : numpy.ndarray, shape (n_pairs,)
        Read-only arrays: the time of each pair in the dataset (s; the middle of the steady
        stretch for staircase levels) and the two angles.
    """

    source: str
    data_sha256: str | None
    experiment: str
    t_s: np.ndarray = field(repr=False)
    motor_angle_rad: np.ndarray = field(repr=False)
    sphere_angle_rad: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        for name in ("t_s", "motor_angle_rad", "sphere_angle_rad"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if not (self.t_s.shape == self.motor_angle_rad.shape == self.sphere_angle_rad.shape):
            raise InvalidParameterError("HysteresisRecord: t_s, motor and sphere angle arrays differ in length")

    @property
    def n_pairs(self) -> int:
        return int(self.motor_angle_rad.size)


def _first_phase_after_init(ds: Dataset) -> int:
    """Index of the first sample after the plan's initialisation phase (phase 0)."""
    if "phase_index" not in ds.data.columns:
        return 0
    phase = ds.data["phase_index"].to_numpy()
    after = np.nonzero(phase > 0)[0]
    return int(after[0]) if after.size else 0


def hysteresis_record(
    ds: Dataset,
    *,
    ratio_window_s: float = 0.1,
    decimate_s: float = 0.01,
) -> HysteresisRecord:
    """Pairs (motor angle, measured sphere angle) of one dataset, from encoder counts only.

    Parameters
    ----------
    ds : ident.dataset.Dataset
        A ``sweep``, ``minor-loops``, ``ratio-test`` or ``staircase`` dataset.
    ratio_window_s : float
        Window of the experimental ratio, s (continuous records).
    decimate_s : float
        Spacing of the kept samples, s (continuous records); the model is rate independent,
        so only the sequence of inputs matters, and the motor moves far less than the
        hysteresis width in 10 ms at the plans' rates.

    Returns
    -------
    HysteresisRecord

    Raises
    ------
    IdentificationError
        Unsupported experiment, or no sample where the flywheel turns fast enough.
    """
    ds = ds.without_truth()
    sha = ds.meta.get("data_sha256")
    if ds.experiment in STEADY_EXPERIMENTS:
        steady = staircase_steady_states(ds)
        if len(steady) < 3:
            raise IdentificationError(
                f"{ds.path}: only {len(steady)} settled staircase levels; need at least 3 for a hysteresis fit"
            )
        t_mid = 0.5 * (steady["t_start_s"].to_numpy() + steady["t_end_s"].to_numpy())
        return HysteresisRecord(str(ds.path), sha, ds.experiment, t_mid,
                                steady["motor_angle_rad"].to_numpy(), steady["sphere_angle_rad"].to_numpy())
    if ds.experiment not in CONTINUOUS_EXPERIMENTS:
        raise IdentificationError(
            f"{ds.path}: experiment {ds.experiment!r} carries no hysteresis record; expected one of "
            f"{list(CONTINUOUS_EXPERIMENTS + STEADY_EXPERIMENTS)}"
        )
    if not (decimate_s > 0 and ratio_window_s > 0):
        raise InvalidParameterError(
            f"decimate_s and ratio_window_s must be > 0 s, got {decimate_s!r} and {ratio_window_s!r}"
        )
    data = ds.data
    t = data["t_s"].to_numpy(dtype=float)
    angle = {
        name: counts_to_angle_rad(data[f"{name}_counts"].to_numpy(), ds.counts_per_rev(name), ds.counter_bits(name))
        for name in ("flywheel", "load", "motor")
    }
    r = experimental_ratio(t, angle["flywheel"], angle["load"], window_s=ratio_window_s)
    phi = measured_sphere_angle_rad(r, ratio_map_of_dataset(ds))
    start = _first_phase_after_init(ds)
    dt = float(np.median(np.diff(t))) if t.size > 1 else decimate_s
    step = max(1, int(round(decimate_s / dt)))
    idx = np.arange(start, t.size, step)
    idx = idx[np.isfinite(phi[idx])]
    if idx.size < 20:
        raise IdentificationError(
            f"{ds.path}: only {idx.size} samples with the flywheel above the ratio threshold; "
            "keep the flywheel driven during hysteresis experiments"
        )
    return HysteresisRecord(str(ds.path), sha, ds.experiment, t[idx], angle["motor"][idx], phi[idx])


@dataclass(frozen=True)
class HysteresisFitResult:
    """What :func:`fit_hysteresis_datasets` found and wrote."""

    document: Any
    selection: Any
    records: tuple[HysteresisRecord, ...]
    holdout_source: str
    holdout_metrics: dict[str, float]
    out_path: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "out": self.out_path,
            "holdout": self.holdout_source,
            "holdout_metrics": dict(self.holdout_metrics),
            "selection": {"chosen": self.selection.results[self.selection.chosen].candidate.label,
                          "reason": self.selection.reason,
                          "candidates": [r.to_dict() for r in self.selection.results]},
            "records": [{"source": r.source, "experiment": r.experiment, "n_pairs": r.n_pairs} for r in self.records],
        }


def _candidates(model: str, n_operators: Sequence[int] | None) -> tuple[hysteresis.Candidate, ...]:
    ops = tuple(int(n) for n in n_operators) if n_operators else (8, 16, 32)
    every = hysteresis.default_candidates(ops)
    if model == "auto":
        return every
    if model in ("pi", "modified-pi", "generalized-pi"):
        chosen = tuple(c for c in every if c.kind == model)
        if model == "modified-pi" and n_operators:
            chosen = tuple(
                hysteresis.Candidate(c.kind, tuple((k, (int(n) if k == "n_operators" else v)) for k, v in c.options))
                for c in chosen for n in ops
            )
        return chosen
    if model == "preisach":
        if n_operators:  # cells per axis of the Preisach grid
            return tuple(hysteresis.Candidate("preisach", (("n_levels", n),)) for n in ops)
        return tuple(c for c in every if c.kind == model)
    raise InvalidParameterError(
        f"model: expected 'auto', 'pi', 'modified-pi', 'generalized-pi' or 'preisach', got {model!r}"
    )


def fit_hysteresis_datasets(
    paths: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    model: str = "auto",
    n_operators: Sequence[int] | None = None,
    holdout: str | os.PathLike[str] | None = None,
    check: str = "warn",
    figures: bool = True,
    rig: str | os.PathLike[str] | None = None,
    holdout_fraction: float = SINGLE_LOG_HOLDOUT_FRACTION,
) -> HysteresisFitResult:
    """Fit motor angle ↦ sphere angle on rig datasets, choose the model on held-out data, save it.

    Parameters
    ----------
    paths : sequence of path-like
        Dataset directories: two or more (one is held out), or one (its tail is held out).
    out : path-like
        Compensator document to write (:func:`hysteresis.save_compensator`); figures go next
        to it (``<stem>-loop.png``, ``<stem>-residuals.png``) unless ``figures`` is False.
    model : {'auto', 'pi', 'modified-pi', 'generalized-pi', 'preisach'}
        Model families to choose from ('auto': every family, scored on held-out RMS and max
        error, :func:`hysteresis.select_model`).
    n_operators : sequence of int, optional
        Candidate numbers of play operators (default 8, 16, 32); for 'preisach', cells per
        axis of the Preisach grid.
    holdout : path-like, optional
        The held-out dataset (one of ``paths``); default the last one.
    check : {'raise', 'warn', 'ignore'}
        What to do when the data look unrepresentable by a rate-independent monotone model.
    rig : path-like, optional
        Partial rig file (ratio map, encoders); its keys win over the datasets' own.
    holdout_fraction : float
        Single dataset: the held-out tail fraction (default :data:`SINGLE_LOG_HOLDOUT_FRACTION`).

    Returns
    -------
    HysteresisFitResult
    """
    if len(paths) < 1:
        raise InvalidParameterError("paths: no dataset given")
    from dhcvt.datasets.rig_description import apply_rig_description, load_rig_description

    description = load_rig_description(rig) if rig is not None else None
    datasets = [apply_rig_description(read_dataset(p), description) for p in paths]
    records = [hysteresis_record(ds) for ds in datasets]
    cands = _candidates(model, n_operators)
    if len(records) == 1:
        if holdout is not None:
            raise InvalidParameterError("holdout: with a single dataset its tail is held out; give two or more datasets to name one")
        if not 0.0 < holdout_fraction < 1.0:
            raise InvalidParameterError(f"holdout_fraction: expected a value in (0, 1), got {holdout_fraction!r}")
        rec = records[0]
        n_hold = int(round(rec.n_pairs * holdout_fraction))
        if rec.n_pairs - n_hold < 10 or n_hold < 10:
            raise IdentificationError(
                f"{rec.source}: {rec.n_pairs} pairs ({rec.experiment}); a single-log fit holds out the last "
                f"{holdout_fraction:g} of them and needs at least 10 on each side (more levels, or a second dataset)"
            )
        k = 0
        order = [0]
        u, y = rec.motor_angle_rad, rec.sphere_angle_rad
        starts: list[int] = []
        selection = hysteresis.select_model(u, y, candidates=cands, n_holdout=n_hold, check=check)
        holdout_desc = f"{rec.source} (last {holdout_fraction:g} of its {rec.n_pairs} pairs)"
    else:
        if holdout is None:
            k = len(records) - 1
        else:
            wanted = Path(holdout).resolve()
            matches = [i for i, ds in enumerate(datasets) if Path(ds.path).resolve() == wanted]
            if not matches:
                raise InvalidParameterError(f"holdout: {os.fspath(holdout)} is not one of the datasets given")
            k = matches[0]
        order = [i for i in range(len(records)) if i != k] + [k]
        u = np.concatenate([records[i].motor_angle_rad for i in order])
        y = np.concatenate([records[i].sphere_angle_rad for i in order])
        lengths = [records[i].n_pairs for i in order]
        starts = list(np.cumsum(lengths)[:-1])
        n_hold = records[k].n_pairs
        selection = hysteresis.select_model(
            u, y, candidates=cands, n_holdout=n_hold, record_starts=starts, check=check,
        )
        holdout_desc = records[k].source
    est = selection.model
    n_fit = u.size - n_hold
    # Held-out score of the chosen candidate as fitted *without* the held-out record (the final
    # model is refitted on everything, so its own error there would flatter it).
    chosen = selection.results[selection.chosen]
    holdout_metrics = {
        "rmse_rad": chosen.holdout_rmse,
        "max_abs_error_rad": chosen.holdout_max_abs_error,
        "rmse_percent_of_span": chosen.holdout_rmse_percent_of_span,
        "max_abs_error_percent_of_span": chosen.holdout_max_abs_error_percent_of_span,
        "fit_percent": chosen.holdout_fit_percent,
        "n_pairs": n_hold,
    }
    y_hat = est.predict(u, record_starts=starts)
    selection_dict = {
        "chosen": chosen.candidate.label,
        "reason": selection.reason,
        "candidates": [r.to_dict() for r in selection.results],
    }
    provenance = {
        "sources": [{"path": r.source, "sha256": r.data_sha256, "experiment": r.experiment} for r in records],
        "holdout": holdout_desc,
        "holdout_metrics": holdout_metrics,
        "selection": selection_dict,
        "rig": {"file": None if rig is None else os.fspath(rig),
                "sources": {str(ds.path): ds.meta["rig"]["parameter_sources"] for ds in datasets}},
        "method": "motor encoder angle -> sphere angle from Δθ_load/Δθ_flywheel and inverse eq. 5.1",
    }
    doc = hysteresis.save_compensator(
        out, est,
        input_name="motor_angle_rad", input_unit="rad",
        output_name="sphere_angle_rad", output_unit="rad",
        provenance=provenance,
    )
    if figures:
        from dhcvt.ident.hysteresis_figures import plot_hysteresis_fit

        stem = Path(out).with_suffix("")
        plot_hysteresis_fit(u, y, y_hat, n_fit, f"{stem}-loop.png", f"{stem}-residuals.png")
        from dhcvt.ident.segment_figures import plot_segments

        plot_segments(datasets, f"{stem}-segments.png")
    return HysteresisFitResult(doc, selection, tuple(records), holdout_desc, holdout_metrics, os.fspath(out))
