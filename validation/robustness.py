"""How robust a compensator is over a fleet of rigs: N validations on rigs drawn within tolerances.

A compensator is identified on one rig; the next prototype has 20 % more backlash and the
friction rises 30 % on a cold morning. :func:`run_study` draws N rigs around a nominal rig file
(:mod:`dhcvt.validation.rig_sampling`), runs the closed-loop validation on each
(:func:`dhcvt.validation.runs.run_validation`: staircase and CPA, compensation off and on; with
a friction file also the friction feed-forward) and gathers the figures of merit:

* zero-phase effective ratio of ``cpa-off`` and ``cpa-hysteresis`` (report eq. 5.2),
* staircase RMS ratio error, off and on (exp. 3, fig. 5.12),
* controllable motion and load tracking RMS error of the CPA runs (table 5.1),

the acceptance checks of each rig (:func:`dhcvt.validation.runs.acceptance_checks`), the
fraction of rigs that pass them, and which varied parameter the failures go with (the
point-biserial correlation of each factor with failing, and the mean factor of failed and
passed rigs).

Output directory::

    study.json            what was asked (inputs' checksums, tolerances, N, seed, plan options)
    rigs/rig-0007.toml    the drawn rig files
    results/rig-0007.json one per finished rig, written (atomically) as it arrives
    runs/rig-0007/        its datasets (only with ``keep_datasets``)
    table.csv, summary.json, distributions.png, failures.png, report.html

**Resuming.** Started again with the same arguments on the same directory, a study skips the
rigs whose result file is there and runs only the missing ones; a directory holding a
*different* study is refused. Rig i's factors and noise seed depend only on (seed, i), so the
results are the same whichever worker ran them, in whichever order.

**Where the runs go.** By default in local worker processes (``workers``, default all cores);
with ``scheduler`` (the address of a Dask ``distributed`` scheduler, or a
``distributed.Client``) the same tasks go to that cluster. A task carries the documents and the
rig file as text, so workers need no shared file system (except for ``keep_datasets``, whose
datasets are written where the worker runs).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dhcvt.acquisition.errors import InvalidParameterError
from dhcvt.acquisition.rig_params import RigParams, load_rig_params
from dhcvt.datasets.errors import DatasetWriteError
from dhcvt.datasets.storage import make_directory, storage_error
from dhcvt.validation.rig_file import rig_toml_text, rig_value, write_rig_toml
from dhcvt.validation.rig_sampling import DISTRIBUTIONS, Tolerance, rig_factors, sampled_rig

__all__ = [
    "METRICS",
    "RobustnessResult",
    "StudyMismatchError",
    "run_rig_task",
    "run_study",
    "summarize_study",
]

STUDY_FORMAT = "dhcvt-robustness"

#: (run label, metric key, column name, description) of the table and the distribution figures.
METRICS: tuple[tuple[str, str, str, str], ...] = (
    ("cpa-off", "zero_phase_effective_ratio", "cpa_off_zero_phase_ratio", "zero-phase effective ratio, off"),
    ("cpa-hysteresis", "zero_phase_effective_ratio", "cpa_hyst_zero_phase_ratio", "zero-phase effective ratio, compensated"),
    ("staircase-off", "ratio_error_rms", "staircase_off_rms", "staircase RMS ratio error, off"),
    ("staircase-hysteresis", "ratio_error_rms", "staircase_hyst_rms", "staircase RMS ratio error, compensated"),
    ("cpa-off", "flywheel_run_down_s", "cpa_off_run_down_s", "flywheel run-down (off), s"),
    ("cpa-both", "controllable_motion_s", "cpa_both_controllable_s", "controllable motion, both compensations, s"),
    ("cpa-both", "tracking_rms_rad", "cpa_both_tracking_rms_rad", "load tracking RMS, both compensations, rad"),
    ("cpa-hysteresis", "tracking_rms_rad", "cpa_hyst_tracking_rms_rad", "load tracking RMS, hysteresis compensation, rad"),
)

#: Checks that judge the uncompensated rig reproducing the report's failure, not the compensator.
UNCOMPENSATED_CHECK_PREFIX = "cpa-off:"


class StudyMismatchError(InvalidParameterError):
    """The output directory holds a study with other arguments."""


def _sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _read_text(path: str | os.PathLike[str], what: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidParameterError(f"{what}: cannot read {os.fspath(path)} ({exc.strerror})") from None


def _write_json(path: Path, doc: Any) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        tmp.write_text(json.dumps(doc, indent=2, allow_nan=True) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise storage_error(
            exc, path, writing="writing a study document",
            kept="the results written before it are kept (the study resumes from them)",
            todo="free space or make the directory writable, then run the same command again",
        ) from None


# --- one rig: the task a worker runs --------------------------------------------------------

def run_rig_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run the validation on one drawn rig; return its result document (module docstring).

    ``task`` holds ``index``, ``rig_toml`` (rig file text), ``compensator_json`` and
    ``friction_json`` (document texts; friction may be None), ``seed`` (simulator noise),
    ``staircase_options``, ``cpa_options``, and ``keep_dir`` (where to copy the datasets, or
    None). Importable and picklable, so that process pools and Dask workers can run it.
    """
    from dhcvt.validation.runs import run_validation

    t0 = time.perf_counter()
    base = {"index": int(task["index"]), "seed": int(task["seed"]), "rig_sha256": _sha256_text(task["rig_toml"]),
            "worker_pid": os.getpid()}
    with tempfile.TemporaryDirectory(prefix=f"dhcvt-rig-{int(task['index']):04d}-") as tmp:
        root = Path(tmp)
        rig_path = root / "rig.toml"
        rig_path.write_text(task["rig_toml"], encoding="utf-8")
        comp = root / "compensator.json"
        comp.write_text(task["compensator_json"], encoding="utf-8")
        friction = None
        if task.get("friction_json") is not None:
            friction = root / "friction.json"
            friction.write_text(task["friction_json"], encoding="utf-8")
        try:
            result = run_validation(
                root / "validation", compensator=comp, friction=friction, backend="sim", rig=str(rig_path),
                seed=int(task["seed"]), staircase_options=task.get("staircase_options") or {},
                cpa_options=task.get("cpa_options") or {}, progress=False, figures=False, truth_channels=(),
            )
        except DatasetWriteError:
            raise  # the host's disk, not the rig: stops the study with its named error
        except (ValueError, RuntimeError) as exc:
            # A rig on which a run yields no metrics (no settled staircase level, an interlock
            # before the zero phase, ...) fails the study's checks; the reason is kept.
            return {**base, "metrics": {}, "statuses": {}, "checks": [], "passed_all": False, "passed": False,
                    "error": f"{type(exc).__name__}: {exc}", "wall_time_s": time.perf_counter() - t0}
        keep = task.get("keep_dir")
        if keep:
            dest = Path(keep)
            if dest.exists():
                shutil.rmtree(dest)
            shutil.copytree(root / "validation" / "datasets", dest)
    checks = [c.to_dict() for c in result.checks]
    comp_checks = [c for c in checks if not c["name"].startswith(UNCOMPENSATED_CHECK_PREFIX)]
    return {
        **base,
        "metrics": {k: dict(v) for k, v in result.metrics.items()},
        "statuses": dict(result.statuses),
        "checks": checks,
        "passed_all": bool(checks) and all(c["passed"] for c in checks),
        "passed": bool(comp_checks) and all(c["passed"] for c in comp_checks),
        "error": None,
        "wall_time_s": time.perf_counter() - t0,
    }


# --- the study ------------------------------------------------------------------------------

@dataclass(frozen=True)
class RobustnessResult:
    """A finished (or partly finished) study: its directory, the per-rig results and the summary."""

    out_dir: str
    results: tuple[Mapping[str, Any], ...]
    summary: Mapping[str, Any]
    ran: tuple[int, ...]
    skipped: tuple[int, ...]

    @property
    def pass_fraction(self) -> float:
        return float(self.summary["pass_fraction"])


def _study_doc(*, compensator_text: str, friction_text: str | None, nominal: RigParams,
               tolerances: Sequence[Tolerance], n: int, seed: int, distribution: str,
               staircase_options: Mapping[str, Any], cpa_options: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "format": STUDY_FORMAT,
        "format_version": 1,
        "compensator_sha256": _sha256_text(compensator_text),
        "friction_sha256": _sha256_text(friction_text) if friction_text is not None else None,
        "rig": nominal.name,
        "rig_parameter_hash": nominal.parameter_hash(),
        "tolerances": [t.to_dict() for t in tolerances],
        "n": int(n),
        "seed": int(seed),
        "distribution": distribution,
        "staircase_options": {k: _jsonable(v) for k, v in staircase_options.items()},
        "cpa_options": {k: _jsonable(v) for k, v in cpa_options.items()},
    }


def _jsonable(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def _rig_name(i: int) -> str:
    return f"rig-{i:04d}"


def _existing_results(results_dir: Path, tasks: Mapping[int, Mapping[str, Any]]) -> dict[int, dict[str, Any]]:
    done: dict[int, dict[str, Any]] = {}
    for i, task in tasks.items():
        path = results_dir / f"{_rig_name(i)}.json"
        if not path.is_file():
            continue
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue  # a torn file (cannot happen with the atomic writes, but be safe): run it again
        if doc.get("rig_sha256") == _sha256_text(task["rig_toml"]) and doc.get("seed") == task["seed"]:
            done[i] = doc
    return done


def _stop_workers(pool: Any) -> None:
    """Cancel what has not started and end the worker processes (their rigs run again on resume)."""
    pool.shutdown(wait=False, cancel_futures=True)
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        terminate()
        return
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()


def _local_results(tasks: Sequence[Mapping[str, Any]], workers: int | None) -> Iterable[dict[str, Any]]:
    import multiprocessing
    import signal
    import threading
    from concurrent.futures import ProcessPoolExecutor, as_completed

    n_workers = max(1, min(len(tasks), workers or os.cpu_count() or 1))
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that may hold threads
    pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx)
    previous = None
    if threading.current_thread() is threading.main_thread():
        def _interrupt(signum: int, frame: Any) -> None:
            raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")

        previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        futures = [pool.submit(run_rig_task, t) for t in tasks]
        for fut in as_completed(futures):
            yield fut.result()
    except BaseException:
        # Interrupted (Ctrl-C, SIGTERM, an error): what finished is on disk; stop the rest.
        _stop_workers(pool)
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    pool.shutdown(wait=True)


def _dask_results(tasks: Sequence[Mapping[str, Any]], scheduler: Any) -> Iterable[dict[str, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise InvalidParameterError(
            "scheduler: the Dask 'distributed' package is not installed; install dhcvt with the 'dask' extra "
            "(pip install 'dhcvt[dask]')"
        ) from None
    own = not isinstance(scheduler, Client)
    client = Client(scheduler) if own else scheduler
    try:
        futures = [client.submit(run_rig_task, t, key=f"dhcvt-{_rig_name(int(t['index']))}-{t['rig_sha'][:12]}",
                                 pure=False) for t in tasks]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        if own:
            client.close()


def _require_study_space(out: Path, nominal: RigParams, compensator: str | os.PathLike[str],
                         friction: str | os.PathLike[str] | None, staircase_options: Mapping[str, Any],
                         cpa_options: Mapping[str, Any], n_todo: int, *, local: bool, workers: int | None,
                         keep_datasets: bool) -> None:
    """Refuse a study whose datasets may not fit: the validations the local workers run at once in
    the temporary directory (Dask workers check their own), every rig's under ``out/runs`` with
    ``keep_datasets``."""
    from dhcvt.datasets.space import require_free_space
    from dhcvt.validation.runs import default_runs, planned_validation_bytes

    runs = default_runs(compensator, friction, staircase_options=staircase_options, cpa_options=cpa_options)
    bits = max(int(spec.counter_bits) for spec in nominal.encoders.values())
    per_rig = planned_validation_bytes(runs, float(nominal.control_period_s), (), bits)
    if local:
        n_workers = max(1, min(n_todo, workers or os.cpu_count() or 1))
        require_free_space(tempfile.gettempdir(), n_workers * per_rig,
                           what=f"the validation datasets of {n_workers} rigs at once (temporary directory)")
    if keep_datasets:
        require_free_space(out / "runs", n_todo * per_rig, what=f"the kept datasets of {n_todo} rigs")


def run_study(
    out_dir: str | os.PathLike[str],
    *,
    compensator: str | os.PathLike[str],
    rig: str | os.PathLike[str],
    tolerances: Sequence[Tolerance | str],
    n: int,
    friction: str | os.PathLike[str] | None = None,
    seed: int = 0,
    distribution: str = "uniform",
    scheduler: Any = None,
    workers: int | None = None,
    keep_datasets: bool = False,
    staircase_options: Mapping[str, Any] | None = None,
    cpa_options: Mapping[str, Any] | None = None,
    figures: bool = True,
    log: Callable[[str], None] | None = None,
    check_space: bool = True,
) -> RobustnessResult:
    """Run (or resume) a robustness study; write results as they arrive and the summary at the end.

    Parameters
    ----------
    out_dir : path-like
        Study directory (module docstring); an existing one with the same arguments is resumed.
    compensator, friction : path-like
        ``dhcvt fit hysteresis`` and (optional) ``dhcvt fit friction`` documents, as for
        ``dhcvt validate``.
    rig : path-like
        Nominal rig file (e.g. ``dhcvt calibrate``'s output) or a shipped rig by name.
    tolerances : sequence of Tolerance or ``"KEY=±P%"``
        What varies.
    n : int
        Number of rigs (≥ 1).
    seed : int
        Seed of the draws (and, through them, of the simulator noise).
    distribution : {'uniform', 'normal'}
        :mod:`dhcvt.validation.rig_sampling`.
    scheduler : str or distributed.Client, optional
        Dask scheduler address (or a client); default local worker processes.
    workers : int, optional
        Local worker processes (default: all cores).
    keep_datasets : bool
        Keep each rig's datasets under ``runs/``.
    staircase_options, cpa_options : mapping, optional
        Plan options of the validation runs (shortened variants for tests).
    figures : bool
        Draw the distribution and failure figures.
    log : callable, optional
        Receives a line per finished rig.
    check_space : bool
        Before any rig runs, refuse (:class:`~dhcvt.datasets.errors.InsufficientSpaceError`) when
        the temporary directory cannot hold the datasets the local workers write at once, or
        ``out_dir/runs`` those of every rig to run with ``keep_datasets``; ``False`` skips it.

    Returns
    -------
    RobustnessResult
    """
    tols = tuple(t if isinstance(t, Tolerance) else Tolerance.parse(t) for t in tolerances)
    if not tols:
        raise InvalidParameterError("tolerances: give at least one --vary KEY=±P%")
    if len({t.key for t in tols}) != len(tols):
        raise InvalidParameterError("tolerances: a key is varied twice")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InvalidParameterError(f"n: expected an integer >= 1, got {n!r}")
    if distribution not in DISTRIBUTIONS:
        raise InvalidParameterError(f"distribution: expected one of {list(DISTRIBUTIONS)}, got {distribution!r}")
    nominal = load_rig_params(rig)
    for t in tols:
        rig_value(nominal, t.key)
    comp_text = _read_text(compensator, "compensator")
    fr_text = _read_text(friction, "friction") if friction is not None else None
    st_opts = dict(staircase_options or {})
    cp_opts = dict(cpa_options or {})
    out = Path(out_dir)
    study = _study_doc(compensator_text=comp_text, friction_text=fr_text, nominal=nominal, tolerances=tols, n=n,
                       seed=seed, distribution=distribution, staircase_options=st_opts, cpa_options=cp_opts)
    study_path = out / "study.json"
    if study_path.is_file():
        previous = json.loads(study_path.read_text(encoding="utf-8"))
        if previous != study:
            diff = sorted(k for k in set(previous) | set(study) if previous.get(k) != study.get(k))
            raise StudyMismatchError(
                f"{out}: holds a robustness study with other arguments (differs in {', '.join(diff)}); "
                "give the same arguments to resume it, or a new --out directory"
            )
    elif out.exists() and any(out.iterdir()):
        raise InvalidParameterError(f"{out}: exists and holds no robustness study (study.json); choose a new --out")
    for sub in ("rigs", "results"):
        make_directory(out / sub, what=f"the study's {sub} directory")
    if not study_path.is_file():
        _write_json(study_path, study)

    tasks: dict[int, dict[str, Any]] = {}
    for i in range(n):
        factors, sim_seed = rig_factors(tols, i, seed=seed, distribution=distribution)
        params = sampled_rig(nominal, tols, factors, name=_rig_name(i))
        text = rig_toml_text(params, header=f"{_rig_name(i)} of a robustness study (seed {seed}): {params.description}")
        rig_file = out / "rigs" / f"{_rig_name(i)}.toml"
        if not rig_file.is_file() or rig_file.read_text(encoding="utf-8") != text:
            write_rig_toml(rig_file, params, header=f"{_rig_name(i)} of a robustness study (seed {seed}): {params.description}")
        tasks[i] = {
            "index": i, "seed": sim_seed, "rig_toml": text, "rig_sha": _sha256_text(text),
            "factors": {t.key: float(f) for t, f in zip(tols, factors, strict=True)},
            "compensator_json": comp_text, "friction_json": fr_text,
            "staircase_options": st_opts, "cpa_options": cp_opts,
            "keep_dir": str((out / "runs" / _rig_name(i)).resolve()) if keep_datasets else None,
        }
    done = _existing_results(out / "results", tasks)
    todo = [tasks[i] for i in sorted(tasks) if i not in done]
    if check_space and todo:
        _require_study_space(out, nominal, compensator, friction, st_opts, cp_opts, len(todo),
                             local=scheduler is None, workers=workers, keep_datasets=keep_datasets)
    if log is not None:
        where = f"Dask scheduler {scheduler}" if scheduler is not None else "local worker processes"
        log(f"{len(done)} of {n} rigs already done; running {len(todo)} on {where}")
    ran: list[int] = []
    if todo:
        stream = _dask_results(todo, scheduler) if scheduler is not None else _local_results(todo, workers)
        for res in stream:
            i = int(res["index"])
            res["factors"] = tasks[i]["factors"]
            res["values"] = {k: rig_value(nominal, k) * f for k, f in tasks[i]["factors"].items()}
            _write_json(out / "results" / f"{_rig_name(i)}.json", res)
            done[i] = res
            ran.append(i)
            if log is not None:
                log(f"  {_rig_name(i)}: {'pass' if res['passed'] else 'FAIL'} ({len(done)}/{n}, "
                    f"{res['wall_time_s']:.1f} s)")
    results = tuple(done[i] for i in sorted(done))
    summary = summarize_study(out, results, tols, figures=figures)
    return RobustnessResult(str(out), results, summary, tuple(sorted(ran)),
                            tuple(sorted(set(done) - set(ran))))


# --- summary --------------------------------------------------------------------------------

def _metric(res: Mapping[str, Any], label: str, key: str) -> float:
    v = res.get("metrics", {}).get(label, {}).get(key)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else float("nan")


def _correlation(x: np.ndarray, y: np.ndarray) -> float:
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.std(x[ok]) == 0 or np.std(y[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(x[ok], y[ok])[0, 1])


def summarize_study(out_dir: str | os.PathLike[str], results: Sequence[Mapping[str, Any]],
                    tolerances: Sequence[Tolerance], *, figures: bool = True) -> dict[str, Any]:
    """Table, statistics, pass fraction and failure correlations; writes ``table.csv``, ``summary.json``, figures.

    The correlation of a factor f with failing is Pearson's r between f and the indicator
    (1 = failed) over the rigs (the point-biserial correlation); NaN when all rigs pass or all
    fail. A check-by-check version is given for every check that failed somewhere.
    """
    import pandas as pd

    out = Path(out_dir)
    rows = []
    for res in results:
        row: dict[str, Any] = {"rig": _rig_name(int(res["index"])), "seed": res["seed"]}
        for t in tolerances:
            row[f"factor:{t.key}"] = res["factors"][t.key]
        for label, key, col, _ in METRICS:
            row[col] = _metric(res, label, key)
        row["passed"] = bool(res["passed"])
        row["passed_all_checks"] = bool(res["passed_all"])
        row["failed_checks"] = res.get("error") or "; ".join(c["name"] for c in res["checks"] if not c["passed"])
        rows.append(row)
    table = pd.DataFrame(rows)
    table.to_csv(out / "table.csv", index=False)
    n = len(results)
    failed = np.array([0.0 if r["passed"] else 1.0 for r in results])
    stats = {}
    for _, _, col, desc in METRICS:
        v = table[col].to_numpy(dtype=float) if n else np.zeros(0)
        fin = v[np.isfinite(v)]
        stats[col] = {"description": desc, "n": int(fin.size),
                      **({"mean": float(np.mean(fin)), "std": float(np.std(fin)), "min": float(np.min(fin)),
                          "p05": float(np.percentile(fin, 5)), "median": float(np.median(fin)),
                          "p95": float(np.percentile(fin, 95)), "max": float(np.max(fin))} if fin.size else {})}
    check_names = sorted({c["name"] for r in results for c in r["checks"]})
    per_check = {}
    for name in check_names:
        flags = [next((c["passed"] for c in r["checks"] if c["name"] == name), None) for r in results]
        present = [f for f in flags if f is not None]
        entry: dict[str, Any] = {"pass_fraction": float(np.mean(present)) if present else float("nan"),
                                 "n": len(present)}
        if present and not all(present):
            ind = np.array([np.nan if f is None else (0.0 if f else 1.0) for f in flags])
            entry["failure_correlation"] = {t.key: _correlation(np.array([r["factors"][t.key] for r in results]), ind)
                                            for t in tolerances}
        per_check[name] = entry
    correlations: dict[str, dict[str, Any]] = {}
    for t in tolerances:
        f = np.array([r["factors"][t.key] for r in results], dtype=float)
        correlations[t.key] = {
            "failure_correlation": _correlation(f, failed),
            "mean_factor_failed": float(np.mean(f[failed == 1])) if failed.any() else float("nan"),
            "mean_factor_passed": float(np.mean(f[failed == 0])) if (failed == 0).any() else float("nan"),
            "metric_correlation": {col: _correlation(f, table[col].to_numpy(dtype=float)) for _, _, col, _ in METRICS},
        }
    finite = {k: abs(v["failure_correlation"]) for k, v in correlations.items() if math.isfinite(v["failure_correlation"])}
    summary: dict[str, Any] = {
        "n_rigs": n,
        "pass_fraction": float(1.0 - failed.mean()) if n else float("nan"),
        "pass_fraction_all_checks": float(np.mean([r["passed_all"] for r in results])) if n else float("nan"),
        "pass_rule": "every acceptance check of the compensated runs passes (the 'cpa-off' checks, which judge "
                     "whether the uncompensated rig reproduces the report's failure, are reported but not required)",
        "tolerances": [t.label() for t in tolerances],
        "failures_correlate_most_with": max(finite, key=lambda k: finite[k]) if finite else None,
        "correlations": correlations,
        "checks": per_check,
        "metrics": stats,
        "figures": [],
    }
    if figures and n:
        from dhcvt.validation.robustness_figures import plot_study

        summary["figures"] = plot_study(table, tolerances, METRICS, out)
        from dhcvt.validation.report_html import write_html_report

        worst = summary["failures_correlate_most_with"]
        intro = (f"Pass fraction {summary['pass_fraction']:.3f} of {n} rigs drawn with "
                 f"{', '.join(t.label() for t in tolerances)} ({summary['pass_rule']}). "
                 + (f"Failures correlate most with {worst} (r = {correlations[worst]['failure_correlation']:.2f})."
                    if worst else "No failure to correlate."))
        write_html_report(out / "report.html", title=f"dhcvt robustness: {n} rigs",
                          metrics={}, checks=[{"name": f"pass fraction: {k}", "value": v["pass_fraction"],
                                               "threshold": "1 = every rig", "passed": v["pass_fraction"] == 1.0}
                                              for k, v in per_check.items()],
                          figures=summary["figures"], intro=intro,
                          files=[(out / "table.csv", "one row per rig: factors, metrics, pass"),
                                 (out / "summary.json", "distributions, pass fractions, correlations")])
    _write_json(out / "summary.json", summary)
    return summary
