"""The main job: acquire → fit → export → validate, on the simulator (``dhcvt demo``).

Steps (each writes under ``OUT``):

1. ``datasets/``: identification runs on the rig backend — ``minor-loops`` (hysteresis fit),
   ``sweep`` (held out to choose the hysteresis model), ``spin-down`` at ratios 0, ±1.5
   (input and output friction), ``friction-sweep`` (reconfiguration friction);
2. ``fit/friction.json`` (:func:`ident.friction.fit_friction_datasets`) and
   ``fit/compensator.json`` (:func:`ident.hysteresis_fit.fit_hysteresis_datasets`), with figures;
3. ``export/c/``: C source of the compensator (:func:`hysteresis.write_c`); ``export/target-c/``:
   the target-side control in C (the C the simulator runs) with the compensator and friction
   documents packed into its layout file
   (:func:`acquisition.target.cexport.write_target_c`);
4. ``validation/``: staircase and CPA runs with and without compensation, and with the ratio
   feedback on top of the compensator (report §6.2 rec. 1; ``ratio_feedback``)
   (:func:`dhcvt.validation.runs.run_validation`), ``metrics.json``;
5. ``report.html`` (:func:`write_report`, :mod:`dhcvt.validation.report_html`): the acceptance
   checks, metrics per run, friction with 95 % intervals, inertias, the hysteresis model choice,
   captioned figures and links to the files; self-contained.

Identification sees only what the encoders recorded (the fits drop ``truth_`` columns); the
runs log no truth channels at all, except where noted for the report's truth check.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor, Future
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from dhcvt.acquisition.errors import InvalidParameterError
from dhcvt.validation.workers import submit_longest_first

__all__ = ["DEMO_OUTPUTS", "DEMO_PROFILES", "DemoResult", "format_summary", "report_documents", "run_demo", "write_report"]

#: What a demo writes into its output directory (and ``overwrite`` removes).
DEMO_OUTPUTS = ("datasets", "fit", "export", "validation", "report.html")

#: Plan options of the identification and validation runs. ``full`` is the default demo;
#: ``quick`` is a shortened variant (tests): fewer minor loops and staircase levels, a
#: shorter CPA motion phase that still exceeds the 20 s of controllable motion the acceptance checks ask for.
#:
#: The validation staircase stays inside ±2.5: the identification sweep is bounded by the
#: interlocks' nominal end stops (15°/65° of *nominal* sphere angle), and with the as-built lag
#: of ≈1.8° the true ratio then reaches only ≈2.7 going up (−3.4 going down). Beyond the
#: compensator's identified motor range its command is clamped (and flagged), so levels at
#: |r| ≥ 3 would measure the end of the identified range, not the compensation.
DEMO_PROFILES: dict[str, dict[str, Any]] = {
    "full": {
        "identification": (
            ("minor-loops", {"rate_per_s": 0.5, "amplitudes": (1.5, 0.8, 0.3), "forc_count": 2}),
            ("sweep", {}),
            ("spin-down", {"ratios": (0.0, 1.5, -1.5)}),
            ("friction-sweep", {"velocities_rad_per_s": (8.0, 32.0)}),
        ),
        "staircase": {"ratio_min": -2.5, "ratio_max": 2.5, "min_hold_s": 1.0, "max_hold_s": 3.0},
        "cpa": {},
    },
    "quick": {
        "identification": (
            ("minor-loops", {"rate_per_s": 0.5, "amplitudes": (1.5, 0.6), "forc_count": 1}),
            ("sweep", {"rate_per_s": 0.35}),
            ("spin-down", {"ratios": (0.0, 1.5, -1.5), "speeds_rad_per_s": (36.651914291880914, 20.0)}),
        ),
        "staircase": {"ratio_min": -2.0, "ratio_max": 2.0, "min_hold_s": 1.0, "max_hold_s": 2.5},
        "cpa": {"motion_time_s": 22.0},
    },
}


@dataclass(frozen=True)
class DemoResult:
    """Where the demo wrote things, and the validation outcome."""

    out_dir: str
    friction_path: str
    compensator_path: str
    c_files: tuple[str, ...]
    validation: Any
    report_path: str
    wall_time_s: float


def _identify(path: Path, name: str, options: Mapping[str, Any], backend: str, rig: str, seed: int,
              address: str | None, progress: bool) -> tuple[float, float]:
    """One identification run on a rig of its own: (run time, seconds it took)."""
    from dhcvt.acquisition.backends import make_rig
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.run_loop import run_plan

    t0 = time.perf_counter()
    rig_obj = make_rig(backend, rig=rig, seed=seed, address=address)
    try:
        result = run_plan(rig_obj, make_plan(name, **options), path, progress=progress, truth_channels=())
    finally:
        rig_obj.close()
    if result.status != "complete":
        raise InvalidParameterError(f"identification run {name!r} ended {result.status}: {result.reason}")
    return result.run_time_s, time.perf_counter() - t0


def _start_identification(out: Path, plans: Any, *, backend: str, rig: str, seed: int, address: str | None,
                          progress: bool, executor: Executor | None = None) -> list[tuple[Any, ...]]:
    """The identification jobs, each with its future when ``executor`` runs it (else None)."""
    jobs = [(out / "datasets" / name, name, dict(options), backend, rig, seed, address, progress)
            for name, options in plans]
    futures: list[Future[tuple[float, float]] | None] = [None] * len(jobs)
    if executor is not None:
        from dhcvt.acquisition.plans import make_plan

        futures = list(submit_longest_first(executor, _identify, jobs,
                                            [make_plan(name, **options).duration_s() for name, options in plans]))
    return [(job, future) for job, future in zip(jobs, futures, strict=True)]


def _finish_identification(started: Sequence[tuple[Any, ...]], log: Callable[[str], None]) -> dict[str, str]:
    """Run (or collect) the identification jobs in order; their dataset paths by plan name."""
    paths: dict[str, str] = {}
    for job, future in started:
        run_time_s, took_s = _identify(*job) if future is None else future.result()
        log(f"  {job[1]}: {run_time_s:.0f} s of run time in {took_s:.1f} s -> {job[0]}")
        paths[job[1]] = str(job[0])
    return paths


def warm_up_simulator(rig: str) -> None:
    """Load what every simulator run loads on its first block, once, in this process.

    The modules of the run loop, the plans and the dataset writer, the git state that each
    dataset's provenance records, the compiled physics kernels (from numba's cache) and the C
    control step (built or loaded from its cache), by running a few periods of the control on a throw-away :class:`~dhcvt.acquisition.target.sim_target.SimTarget`
    (no file is written). Called before the worker processes fork, so that they inherit it
    instead of each loading its own copy (about a second of CPU each), as ``serve-sim`` does
    before its first session.
    """
    for name in ("dhcvt.acquisition.plans", "dhcvt.acquisition.run_loop", "dhcvt.datasets.writer"):
        importlib.import_module(name)
    from dhcvt.acquisition.remote.sim_serve import target_documents
    from dhcvt.acquisition.rig_params import load_rig_params
    from dhcvt.acquisition.target.blocks import setpoint_block
    from dhcvt.acquisition.target.documents import control_document
    from dhcvt.acquisition.target.sim_target import SimTarget
    from dhcvt.datasets.dataset import software_provenance

    software_provenance()  # the git state every dataset records, read once for all the workers
    params = load_rig_params(rig)
    target = SimTarget(params, seed=0)
    try:
        target.configure(target_documents({"control": control_document(params)}))
        target.run_block(setpoint_block(0, 10))
    finally:
        target.close()


def _warm_up_fits() -> None:
    """Import the fits' and figures' modules (and pyplot with the Agg backend) and load the
    hysteresis models' compiled kernels (:func:`dhcvt.hysteresis.play.load_fit_kernels`) before
    the workers fork: each worker draws figures and fits the model-choice candidates, and would
    otherwise import and load its own copy (about 0.3 s of CPU per process for the kernels)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    for name in ("matplotlib.pyplot", "dhcvt.ident.friction", "dhcvt.ident.friction_figures",
                 "dhcvt.ident.hysteresis_figures", "dhcvt.ident.segment_figures", "dhcvt.ident.validation_figures",
                 "dhcvt.validation.acceptance", "dhcvt.validation.evaluate"):
        importlib.import_module(name)
    from dhcvt.hysteresis.play import load_fit_kernels

    load_fit_kernels()


def _start_when_fitted(validation: Any, labels: Sequence[str], fit: Future[Any]) -> None:
    """Start the validation runs ``labels`` once the fit they need ended well (else they start,
    and fail, with the others)."""
    if not fit.cancelled() and fit.exception() is None:
        validation.start(labels, when_idle=True)


def _cpa_documents(rig: str, compensator: Path, friction: Path, cpa_options: Mapping[str, Any]) -> Any:
    """The documents of the compensated CPA run (what the target is given), for the C export."""
    from dhcvt.acquisition.plan import RigInfo
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.rig_params import load_rig_params

    params = load_rig_params(rig)
    plan = make_plan("cpa", compensator=str(compensator), input_friction=str(friction), **dict(cpa_options))
    return plan.begin(RigInfo(params.control_period_s, params.encoders, params))


def run_demo(
    out_dir: str | os.PathLike[str],
    *,
    backend: str = "sim",
    rig: str = "as-built",
    seed: int = 0,
    address: str | None = None,
    profile: str = "full",
    progress: bool = False,
    overwrite: bool = False,
    ratio_feedback: bool = True,
    log: Callable[[str], None] = print,
    workers: int | None = None,
) -> DemoResult:
    """Run the whole pipeline (module docstring) and return what it wrote and measured.

    Parameters
    ----------
    out_dir : path-like
        Output directory (created; must not already hold a demo's datasets).
    backend, rig, seed, address
        As for ``dhcvt acquire``.
    profile : {'full', 'quick'}
        Run lengths (:data:`DEMO_PROFILES`).
    progress : bool
        Progress bars of the individual runs.
    overwrite : bool
        Remove a previous demo's outputs in ``out_dir`` first (only the paths a demo writes:
        ``datasets/``, ``fit/``, ``export/``, ``validation/``, ``report.html``).
    ratio_feedback : bool
        Validate also with the ratio feedback on top of the compensator (``staircase-feedback``,
        ``cpa-feedback``), beside the feed-forward alone.
    log : callable
        Receives one line per step.
    workers : int, optional
        Worker processes for the independent runs and fits (:mod:`dhcvt.validation.workers`;
        default: one per core, 1 runs everything in this process). The outputs are the same
        either way; the runs go to workers only on the simulator, and never with
        ``progress`` (one progress bar at a time).
    """
    from dhcvt import hysteresis
    from dhcvt.acquisition.target.cexport import write_target_c
    from dhcvt.ident.friction import fit_friction_datasets
    from dhcvt.ident.hysteresis_fit import fit_hysteresis_datasets
    from dhcvt.validation.runs import ValidationQueue, default_runs
    from dhcvt.validation.workers import worker_pool

    if profile not in DEMO_PROFILES:
        raise InvalidParameterError(f"profile: expected one of {sorted(DEMO_PROFILES)}, got {profile!r}")
    conf = DEMO_PROFILES[profile]
    out = Path(out_dir)
    previous = [out / name for name in DEMO_OUTPUTS if (out / name).exists()]
    if previous and not overwrite:
        raise InvalidParameterError(
            f"{out}: already holds a demo's outputs ({', '.join(p.name for p in previous)}); "
            "choose a new --out directory or pass --overwrite"
        )
    for path in previous:
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    if backend == "sim":  # before the workers fork (they inherit it)
        warm_up_simulator(rig)
        _warm_up_fits()
    fit_dir = out / "fit"
    friction_path = fit_dir / "friction.json"
    comp_path = fit_dir / "compensator.json"
    with worker_pool(workers) as pool:
        run_pool = pool if backend == "sim" and not progress else None
        # The validation runs that need no fit (compensation off) start with the fits, and the
        # one that needs only the friction as soon as it is fitted; they run only when no fit
        # waits (JobQueue.submit_when_idle), on a worker that this process leaves idle while it
        # reads datasets or refits the chosen model.
        validation = ValidationQueue(
            out / "validation", default_runs(comp_path, friction_path, staircase_options=conf["staircase"],
                                             cpa_options=conf["cpa"], ratio_feedback=ratio_feedback),
            backend=backend, rig=rig, seed=seed, address=address, progress=progress, executor=run_pool)
        log(f"[1/5] acquire identification datasets ({backend}, rig {rig}, seed {seed})")
        identification = _start_identification(out, conf["identification"], backend=backend, rig=rig, seed=seed,
                                               address=address, progress=progress, executor=run_pool)
        ds = _finish_identification(identification, log)

        log("[2/5] fit friction and hysteresis (encoder data only)")
        fit_dir.mkdir(exist_ok=True)
        friction_sources = [ds[n] for n in ("spin-down", "friction-sweep") if n in ds]
        # the friction fit (and its figures) beside the hysteresis candidates' fits
        friction_job = None if pool is None else pool.submit(fit_friction_datasets, friction_sources, friction_path)
        if friction_job is None:
            fr, _ = fit_friction_datasets(friction_sources, friction_path)
        else:  # a worker is free while this process reads the hysteresis datasets
            validation.start([r.label for r in validation.runs
                              if not (r.hysteresis_compensation or r.friction_compensation)], when_idle=True)
            friction_only = [r.label for r in validation.runs if r.friction_compensation and not r.hysteresis_compensation]
            friction_job.add_done_callback(partial(_start_when_fitted, validation, friction_only))
        hy = fit_hysteresis_datasets([ds["minor-loops"], ds["sweep"]], comp_path, executor=pool)
        if friction_job is not None:
            fr, _ = friction_job.result()
        validation.start()  # every run's documents are written: the rest of the runs, while this process exports
        assert fr.input is not None  # the spin-down run measures the input friction
        log(f"  input friction: Coulomb {fr.input.coulomb_torque_Nm:.4g} N·m, viscous "
            f"{fr.input.viscous_Nm_s_per_rad:.4g} N·m·s/rad (flywheel shaft)")
        if fr.output is not None:
            log(f"  output friction: Coulomb {fr.output.coulomb_torque_Nm:.4g} N·m, viscous "
                f"{fr.output.viscous_Nm_s_per_rad:.4g} N·m·s/rad (load shaft)")
        log(f"  hysteresis: {hy.selection.results[hy.selection.chosen].candidate.label}, held-out RMS "
            f"{hy.holdout_metrics['rmse_rad'] * 180 / 3.141592653589793:.3g}° of sphere angle")

        log("[3/5] export the compensator (JSON + C)")
        doc = hysteresis.load_compensator(comp_path)
        c_files = tuple(hysteresis.write_c(out / "export" / "c", doc.inverse, input_name=doc.input_name,
                                           output_name=doc.output_name))
        log(f"  {comp_path}; C source: {', '.join(Path(p).name for p in c_files)}")
        target_c_dir = out / "export" / "target-c"
        write_target_c(target_c_dir, _cpa_documents(rig, comp_path, friction_path, conf["cpa"]))
        log(f"  target-side control in C, compensator and friction in its layout file: {target_c_dir}")

        log("[4/5] validate: staircase and CPA, compensation off and on")
        val = validation.finish(on_run=lambda label: log(f"  {label}"))

    log("[5/5] report")
    report = write_report(out / "report.html", val, comp_path, friction_path, c_files, datasets=ds,
                          extra_files=[(str(target_c_dir), "target-side control in C, compensator and friction in its layout file")],
                          intro=f"dhcvt demo on the {backend} backend, rig {rig}, seed {seed}, profile {profile}: "
                                "identification runs, friction and hysteresis fits on their encoder data, then "
                                "the validation runs with compensation off and on.")
    return DemoResult(str(out), str(friction_path), str(comp_path), c_files, val, report,
                      time.perf_counter() - t_start)


REPORT_TITLE = "dhcvt: DH-CVT hysteresis and friction compensation"


def _read_json(path: str | os.PathLike[str]) -> Any:
    return json.loads(Path(path).read_text(encoding="utf-8"))


def report_documents(
    friction_path: str | os.PathLike[str] | None, compensator_path: str | os.PathLike[str] | None
) -> tuple[Any, Any, str]:
    """(friction document, model-choice record, model output unit) from the fit files (None where absent)."""
    friction = _read_json(friction_path) if friction_path is not None else None
    selection, output_unit = None, "rad"
    if compensator_path is not None:
        comp = _read_json(compensator_path)
        selection = (comp.get("provenance") or {}).get("selection")
        output_unit = str((comp.get("output") or {}).get("unit", "rad"))
    return friction, selection, output_unit


def write_report(
    target: str | os.PathLike[str],
    validation: Any,
    compensator_path: str | os.PathLike[str],
    friction_path: str | os.PathLike[str] | None = None,
    c_files: tuple[str, ...] = (),
    *,
    datasets: Mapping[str, str] | None = None,
    extra_files: Sequence[tuple[str, str]] = (),
    intro: str = "",
) -> str:
    """``report.html`` at ``target`` from the files a validation wrote (``metrics.json`` in its
    ``out_dir``) and the fits it used (friction and compensator JSON, and their figures)."""
    from dhcvt.validation.report_html import write_html_report

    metrics_path = Path(validation.out_dir) / "metrics.json"
    doc = _read_json(metrics_path)
    friction, selection, output_unit = report_documents(friction_path, compensator_path)
    figures = list(doc.get("figures", []))
    files: list[tuple[str, str]] = [(str(metrics_path), "metrics of every validation run and the acceptance checks")]
    if friction_path is not None:
        fp = Path(friction_path)
        figures += [str(p) for p in sorted(fp.parent.glob(f"{fp.stem}_*.png"))]
        files.append((str(fp), "identified friction and inertias, with intervals, coast-down fits, sweep levels"))
    cp = Path(compensator_path)
    figures += [str(p) for p in sorted(cp.parent.glob(f"{cp.stem}-*.png"))]
    files.append((str(cp), "the hysteresis compensator: model, inverse, model choice, provenance"))
    files += [(p, "compensator as C source") for p in c_files]
    files += list(extra_files)
    for label, path in (datasets or {}).items():
        files.append((path, f"identification dataset ({label})"))
    target_runs = {}
    for label, path in (doc.get("datasets") or {}).items():
        files.append((path, f"validation dataset ({label})"))
        meta_path = Path(path) / "meta.json"
        run = _read_json(meta_path).get("target_run") if meta_path.is_file() else None
        if isinstance(run, Mapping):
            target_runs[label] = run
    return write_html_report(
        target, title=REPORT_TITLE, metrics=doc["runs"], checks=doc["checks"], figures=figures,
        friction=friction, selection=selection, output_unit=output_unit, files=files, intro=intro,
        target_runs=target_runs,
    )


def _text_table(table: Any, indent: str = "") -> list[str]:
    rows = [list(table.header)] + [list(r) for r in table.rows]
    if table.marked is not None:
        rows[table.marked + 1][0] = "*" if rows[table.marked + 1][0] else rows[table.marked + 1][0]
    from dhcvt.validation.report_tables import is_numeric

    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    def mostly_numbers(i: int) -> bool:
        cells = [r[i] for r in rows[1:] if r[i].strip()]
        return i > 0 and 2 * sum(map(is_numeric, cells)) > len(cells)

    numeric = [mostly_numbers(i) for i in range(len(widths))]
    lines = [indent + "  ".join(c.rjust(w) if numeric[i] else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))).rstrip()
             for r in rows]
    lines.insert(1, indent + "  ".join("-" * w for w in widths))
    return lines + [indent + n for n in table.notes]


def format_summary(
    metrics: Mapping[str, Mapping[str, Any]],
    checks: Any,
    *,
    friction: Mapping[str, Any] | None = None,
    selection: Mapping[str, Any] | None = None,
    output_unit: str = "rad",
) -> str:
    """The terminal summary: metrics table and acceptance checks; with ``friction`` (the friction
    document) its table and the inertias, with ``selection`` the hysteresis model choice."""
    from dhcvt.validation.report_tables import (
        format_value,
        friction_table,
        inertia_table,
        metrics_table,
        model_choice_table,
    )

    lines = _text_table(metrics_table(metrics))
    lines.append("")
    for c in checks:
        mark = "pass" if c.passed else "FAIL"
        lines.append(f"  [{mark}] {c.name}: {format_value(c.value)} ({c.threshold})")
    if friction is not None:
        lines += ["", "friction (95 % intervals):"] + _text_table(friction_table(friction), "  ")
        inertia = inertia_table(friction)
        if inertia is not None:
            lines += ["", "inertias:"] + _text_table(inertia, "  ")
    if selection is not None:
        lines += ["", "hysteresis model choice (* chosen):"] + _text_table(
            model_choice_table(selection, output_unit=output_unit), "  ")
    return "\n".join(lines)
