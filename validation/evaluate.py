"""Evaluate logs that already exist: the metrics, acceptance checks, figures and report of a validation.

``dhcvt validate`` runs the staircase and CPA experiments and then evaluates its own datasets
with :func:`evaluate_datasets`; ``dhcvt evaluate DATASET...`` evaluates any datasets the same way:
runs recorded earlier, on another rig, or imported from another tool (a 20-sim 4C export
through ``dhcvt datasets import``). Nothing here needs the simulator:

* metrics per dataset (:mod:`dhcvt.ident.validation_metrics`, encoder data only): CPA runs
  (experiment ``cpa``) and staircase runs (``staircase``); a log without the plan's markers gets
  its phases and steps from the signals (:mod:`dhcvt.ident.segments`), and what a missing column
  prevents is NaN and named under ``not_measured``;
* acceptance checks (:func:`dhcvt.validation.runs.acceptance_checks`) on the runs whose labels
  are those of the validation table (``cpa-off``, ``cpa-hysteresis``, ``staircase-off``, ...);
  a dataset's label is its directory name, or ``LABEL=PATH``;
* figures (:func:`dhcvt.ident.validation_figures.plot_validation`), ``metrics.json`` and
  ``report.html`` (:func:`dhcvt.validation.report_html.write_html_report`).

Rig keys the metrics need (the flywheel inertia for its energy, the ratio map for staircase
sphere angles) come from each dataset or a ``--rig`` file, which wins; ``metrics.json`` records
which was used (``rig``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor, Future
from pathlib import Path
from typing import Any

from dhcvt.acquisition.errors import InvalidParameterError

__all__ = ["evaluate_datasets", "parse_labelled"]

#: Compensation of the runs of the validation table, by label: (hysteresis, friction).
_TABLE_FLAGS = {
    "staircase-off": (False, False), "staircase-hysteresis": (True, False), "cpa-off": (False, False),
    "cpa-hysteresis": (True, False), "cpa-friction": (False, True), "cpa-both": (True, True),
    "staircase-feedback": (True, False),
}


def parse_labelled(items: Sequence[str | os.PathLike[str]]) -> dict[str, str]:
    """``["cpa-off=runs/a", "runs/b"]`` → ``{"cpa-off": "runs/a", "b": "runs/b"}`` (labels unique)."""
    out: dict[str, str] = {}
    for item in items:
        text = os.fspath(item)
        label, sep, path = text.partition("=")
        if not sep or os.path.exists(text):
            label, path = Path(text).name, text
        if label in out:
            raise InvalidParameterError(f"dataset label {label!r} given twice; use LABEL=PATH to tell them apart")
        out[label] = path
    return out


def _flags(label: str, ds: Any) -> tuple[bool, bool]:
    if label in _TABLE_FLAGS:
        return _TABLE_FLAGS[label]
    params = ds.parameters
    return bool(params.get("compensator")), bool(params.get("input_friction"))


def load_for_evaluation(path: str | os.PathLike[str], description: Any = None) -> Any:
    """A dataset as :func:`evaluate_datasets` reads it: incomplete ones too (a run that ended
    early is evaluated as far as it went), with the rig description's keys applied."""
    from dhcvt.datasets.dataset import read_dataset
    from dhcvt.datasets.rig_description import apply_rig_description

    return apply_rig_description(read_dataset(path, allow_incomplete=True), description)


def evaluate_datasets(
    datasets: Mapping[str, str | os.PathLike[str]] | Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    *,
    rig: str | os.PathLike[str] | None = None,
    figures: bool = True,
    report: bool = True,
    statuses: Mapping[str, str] | None = None,
    compensation: Mapping[str, tuple[bool, bool]] | None = None,
    feedback: Mapping[str, bool] | None = None,
    title: str = "dhcvt: evaluation of CPA and staircase runs",
    executor: Executor | None = None,
    loaded: Mapping[str, Any] | None = None,
) -> Any:
    """Metrics, acceptance checks, figures, ``metrics.json`` and ``report.html`` of existing datasets.

    Parameters
    ----------
    datasets : mapping label → path, or sequence of paths / ``LABEL=PATH``
        ``cpa`` and ``staircase`` datasets (others raise, naming the experiment).
    out_dir : path-like
        Directory for ``metrics.json``, the figures and ``report.html`` (created).
    rig : path-like, optional
        Partial rig file; its keys win over each dataset's.
    figures, report : bool
        Draw the figures; write the HTML report.
    statuses, compensation : mapping, optional
        Per label: how the run ended, and whether (hysteresis, friction) compensation was on
        (default: from the validation table's labels, else from the experiment's parameters).
    feedback : mapping, optional
        Per label: whether the ratio feedback was on (default: the experiment's
        ``ratio_feedback`` parameter).
    executor : concurrent.futures.Executor, optional
        Draw the CPA and the staircase figures in these worker processes while the metrics
        are computed here (:func:`dhcvt.validation.workers.worker_pool`); the same figures.
    loaded : mapping label → dataset, optional
        Datasets of ``datasets`` already read (:func:`load_for_evaluation` with the same rig
        description; e.g. each as its run ended); the others are read here.

    Returns
    -------
    dhcvt.validation.runs.ValidationResult
    """
    from dhcvt.datasets.rig_description import load_rig_description
    from dhcvt.validation.acceptance import (
        ValidationResult,
        _metrics_of,
        acceptance_checks,
        friction_energy_check,
    )

    paths = dict(datasets) if isinstance(datasets, Mapping) else parse_labelled(datasets)
    if not paths:
        raise InvalidParameterError("evaluate: no dataset given")
    description = load_rig_description(rig) if rig is not None else None
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    given = dict(loaded or {})
    loaded = {label: given[label] if label in given else load_for_evaluation(p, description)
              for label, p in paths.items()}
    drawing: list[Future[list[str]]] = []
    if figures and executor is not None:
        from dhcvt.ident.validation_figures import plot_validation

        for experiment in ("cpa", "staircase"):  # the order of plot_validation's figures
            some = {label: ds for label, ds in loaded.items() if ds.experiment == experiment}
            if some:
                drawing.append(executor.submit(plot_validation, some, out))
    metrics: dict[str, dict[str, Any]] = {}
    for label, ds in loaded.items():
        m = _metrics_of(ds)
        if ds.experiment == "cpa":
            m.update(friction_energy_check(ds))
        hy, fr = (compensation or {}).get(label) or _flags(label, ds)
        m["hysteresis_compensation"] = hy
        m["friction_compensation"] = fr
        fb = (feedback or {}).get(label)
        m["ratio_feedback"] = bool(ds.parameters.get("ratio_feedback")) if fb is None else bool(fb)
        metrics[label] = m
    checks = acceptance_checks(metrics)
    figure_paths: tuple[str, ...] = ()
    if drawing:
        figure_paths = tuple(path for job in drawing for path in job.result())
    elif figures:
        from dhcvt.ident.validation_figures import plot_validation

        figure_paths = tuple(plot_validation(loaded, out))
    all_statuses = {label: ds.status if ds.reason is None else f"{ds.status}: {ds.reason}" for label, ds in loaded.items()}
    all_statuses.update(statuses or {})
    report_path = None
    if report:
        from dhcvt.validation.report_html import write_html_report

        report_path = write_html_report(out / "report.html", title=title, metrics=metrics,
                                        checks=[c.to_dict() for c in checks], figures=figure_paths)
    result = ValidationResult(
        str(out), metrics, checks, {k: str(v) for k, v in paths.items()}, all_statuses, figure_paths,
        report=report_path,
        rig={"file": None if rig is None else os.fspath(rig),
             "sources": {label: ds.meta["rig"]["parameter_sources"] for label, ds in loaded.items()}},
    )
    text = json.dumps(result.to_dict(), indent=2, allow_nan=True)
    tmp = out / "metrics.json.tmp"
    tmp.write_text(text + "\n", encoding="utf-8")
    os.replace(tmp, out / "metrics.json")
    return result
