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
initialisation begins, and the ratio controller resets its compensator there too (or from the
state after a first cycle, ``initial_state='settled'``, :mod:`hysteresis.experiments`). The type
and order of the model are chosen by :func:`hysteresis.select_model` by cross-validation: each
dataset is an experiment, held out in turn (leave one experiment out); ``holdout`` holds out
that one only. Given a single dataset, blocks of its record between reversals are held out in
turn (each branch between reversals, the minor loops' deciding, when the record has minor loops
inside its major loop; blocks of levels for a short staircase, :mod:`hysteresis.folds`), or its
tail when a ``holdout_fraction`` is given.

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
from concurrent.futures import Executor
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
#: Fraction of a single dataset's pairs held out (its tail) when a tail hold-out is asked for.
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
            "selection": self.selection.to_dict(),
            "records": [{"source": r.source, "experiment": r.experiment, "n_pairs": r.n_pairs} for r in self.records],
        }


def _held_out_pairs(n: int, folds: Sequence[Any]) -> int:
    """Pairs held out at least once (an experiment and a block of it count once)."""
    held = np.zeros(n, dtype=bool)
    for f in folds:
        held[f.start:f.stop] = True
    return int(np.count_nonzero(held))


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
    holdout_fraction: float | None = None,
    initial_state: str = "virgin",
    executor: Executor | None = None,
) -> HysteresisFitResult:
    """Fit motor angle ↦ sphere angle on rig datasets, choose the model on held-out data, save it.

    Parameters
    ----------
    paths : sequence of path-like
        Dataset directories, each an experiment: two or more (each held out in turn), or one
        (blocks of it held out in turn).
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
        Hold out this dataset only (one of ``paths``); default each in turn.
    check : {'raise', 'warn', 'ignore'}
        What to do when the data look unrepresentable by a rate-independent monotone model.
    rig : path-like, optional
        Partial rig file (ratio map, encoders); its keys win over the datasets' own.
    holdout_fraction : float, optional
        Single dataset: hold out this tail fraction only (e.g.
        :data:`SINGLE_LOG_HOLDOUT_FRACTION`) instead of cross-validating over blocks.
    initial_state : {'virgin', 'settled'}
        The state every dataset starts from (:mod:`hysteresis.experiments`); the document
        records it, and ``dhcvt apply`` uses it.
    executor : concurrent.futures.Executor, optional
        Worker processes for the cross-validation fits (:func:`hysteresis.select_model`) and
        the figures.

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
    names = [r.source for r in records]
    if len(records) == 1:
        if holdout is not None:
            raise InvalidParameterError(
                "holdout: with a single dataset blocks of it are held out; give two or more datasets to name one"
            )
        if holdout_fraction is not None and not 0.0 < holdout_fraction < 1.0:
            raise InvalidParameterError(f"holdout_fraction: expected a value in (0, 1), got {holdout_fraction!r}")
        rec = records[0]
        n_hold = None if holdout_fraction is None else int(round(rec.n_pairs * holdout_fraction))
        if n_hold is not None and (rec.n_pairs - n_hold < 10 or n_hold < 10):
            raise IdentificationError(
                f"{rec.source}: {rec.n_pairs} pairs ({rec.experiment}); holding out the last {holdout_fraction:g} of "
                "them leaves fewer than 10 on one side (leave --holdout-fraction out to cross-validate over blocks)"
            )
        order = [0]
        u, y = rec.motor_angle_rad, rec.sphere_angle_rad
        starts: list[int] = []
    else:
        if holdout_fraction is not None:
            raise InvalidParameterError("holdout_fraction: applies to a single dataset; with several, each is held out in turn")
        order = list(range(len(records)))
        n_hold = None
        if holdout is not None:
            wanted = Path(holdout).resolve()
            matches = [i for i, ds in enumerate(datasets) if Path(ds.path).resolve() == wanted]
            if not matches:
                raise InvalidParameterError(f"holdout: {os.fspath(holdout)} is not one of the datasets given")
            order = [i for i in range(len(records)) if i != matches[0]] + [matches[0]]
            n_hold = records[matches[0]].n_pairs
        u = np.concatenate([records[i].motor_angle_rad for i in order])
        y = np.concatenate([records[i].sphere_angle_rad for i in order])
        starts = [int(v) for v in np.cumsum([records[i].n_pairs for i in order])[:-1]]
    selection = hysteresis.select_model(
        u, y, candidates=cands, n_holdout=n_hold, record_starts=starts, check=check, start_state=initial_state,
        experiment_names=[names[i] for i in order], executor=executor,
    )
    if n_hold is not None and len(records) > 1:
        holdout_desc = names[order[-1]]
    elif n_hold is not None:
        holdout_desc = f"{names[0]} (last {holdout_fraction:g} of its {records[0].n_pairs} pairs)"
    else:
        holdout_desc = selection.scheme
    est = selection.model
    # Cross-validated scores of the chosen candidate (each held-out part predicted by a model
    # fitted without it; the final model is refitted on everything, so its own error there
    # would flatter it).
    chosen = selection.results[selection.chosen]
    holdout_metrics = {
        "rmse_rad": chosen.holdout_rmse,
        "max_abs_error_rad": chosen.holdout_max_abs_error,
        "rmse_percent_of_span": chosen.holdout_rmse_percent_of_span,
        "max_abs_error_percent_of_span": chosen.holdout_max_abs_error_percent_of_span,
        "fit_percent": chosen.holdout_fit_percent,
        "n_pairs": _held_out_pairs(u.size, selection.folds),
    }
    n_fit = u.size - (n_hold if n_hold is not None else int(selection.folds[-1].stop - selection.folds[-1].start))
    y_hat = est.predict(u, record_starts=starts)
    selection_dict = selection.to_dict()
    provenance = {
        "sources": [{"path": r.source, "sha256": r.data_sha256, "experiment": r.experiment} for r in records],
        "holdout": holdout_desc,
        "holdout_metrics": holdout_metrics,
        "initial_state": initial_state,
        "selection": selection_dict,
        "rig": {"file": None if rig is None else os.fspath(rig),
                "sources": {str(ds.path): ds.meta["rig"]["parameter_sources"] for ds in datasets}},
        "method": "motor encoder angle -> sphere angle from Δθ_load/Δθ_flywheel and inverse eq. 5.1",
    }
    doc = hysteresis.save_compensator(
        out, est, initial_state=initial_state,
        input_name="motor_angle_rad", input_unit="rad",
        output_name="sphere_angle_rad", output_unit="rad",
        provenance=provenance,
    )
    if figures:  # in the workers when there are some, the two figures side by side
        from dhcvt.ident.hysteresis_figures import plot_hysteresis_fit
        from dhcvt.ident.segment_figures import plot_segments

        stem = Path(out).with_suffix("")
        jobs: list[tuple[Any, ...]] = [
            (plot_hysteresis_fit, u, y, y_hat, n_fit, f"{stem}-loop.png", f"{stem}-residuals.png"),
            (plot_segments, datasets, f"{stem}-segments.png")]
        if executor is None:
            for fn, *args in jobs:
                fn(*args)
        else:
            for drawn in [executor.submit(fn, *args) for fn, *args in jobs]:
                drawn.result()
    return HysteresisFitResult(doc, selection, tuple(records), holdout_desc, holdout_metrics, os.fspath(out))
