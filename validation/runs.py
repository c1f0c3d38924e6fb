"""Closed-loop validation: the report's experiments with and without compensation (report §5.3–5.4, §6.2).

Runs, on one backend and with one seed, so that only the compensation differs:

==========================  ===========================================================
label                       plan and plug-ins
==========================  ===========================================================
``staircase-off``           ``staircase`` (exp. 3, fig. 5.12), no compensator
``staircase-hysteresis``    ``staircase`` with the hysteresis compensator
``cpa-off``                 ``cpa`` (table 5.1), no compensation (the report's experiment)
``cpa-hysteresis``          ``cpa`` with the hysteresis compensator only
``cpa-friction``            ``cpa`` with the friction feed-forward only (needs a friction file)
``cpa-both``                ``cpa`` with both
``staircase-feedback``      ``staircase`` with the compensator and the ratio feedback (report §6.2
                            rec. 1: feed-forward + PI on the measured ratio), with ``ratio_feedback``
``cpa-feedback``            ``cpa`` with the compensator, the friction feed-forward when given, and
                            the ratio feedback, with ``ratio_feedback``
==========================  ===========================================================

So the feed-forward alone (``staircase-hysteresis``, ``cpa-both`` or ``cpa-hysteresis``) and the
feed-forward with the ratio feedback stand side by side in the metrics and the report.

Each run is a dataset under ``OUT/datasets/<label>``; they are then evaluated as any existing
logs would be (:func:`dhcvt.validation.evaluate.evaluate_datasets`, ``dhcvt evaluate``): the figures
of merit (:mod:`ident.validation_metrics`, encoder data only) go to ``OUT/metrics.json`` (and
``OUT/report.html``) together with
the acceptance checks of the failed experiment's remedy (:func:`acceptance_checks`), each with its measured value and
threshold. The friction feed-forward is the input motor of report §6.2 rec. 3, driven from the
*identified* friction (``dhcvt fit friction``), never from the simulator's parameters.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor, Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dhcvt.acquisition.errors import InvalidParameterError
from dhcvt.validation.acceptance import (  # re-exported: part of this module's API
    ENERGY_TRUTH_CHANNELS,
    AcceptanceCheck,
    ValidationResult,
    acceptance_checks,
)

__all__ = [
    "AcceptanceCheck",
    "ValidationResult",
    "ValidationQueue",
    "ValidationRun",
    "acceptance_checks",
    "default_runs",
    "run_validation",
]


@dataclass(frozen=True)
class ValidationRun:
    """One run of the validation: a label, a plan name and its options (plug-ins as paths)."""

    label: str
    plan: str
    options: tuple[tuple[str, Any], ...] = ()
    hysteresis_compensation: bool = False
    friction_compensation: bool = False
    ratio_feedback: bool = False


def default_runs(
    compensator: str | os.PathLike[str],
    friction: str | os.PathLike[str] | None = None,
    *,
    staircase_options: Mapping[str, Any] | None = None,
    cpa_options: Mapping[str, Any] | None = None,
    ratio_feedback: bool = False,
) -> tuple[ValidationRun, ...]:
    """The runs of the module table (``cpa-friction`` and ``cpa-both`` only with ``friction``;
    ``staircase-feedback`` and ``cpa-feedback`` only with ``ratio_feedback``)."""
    comp = os.fspath(compensator)
    st = tuple((staircase_options or {}).items())
    cp = tuple((cpa_options or {}).items())
    runs = [
        ValidationRun("staircase-off", "staircase", st),
        ValidationRun("staircase-hysteresis", "staircase", st + (("compensator", comp),), True, False),
        ValidationRun("cpa-off", "cpa", cp),
        ValidationRun("cpa-hysteresis", "cpa", cp + (("compensator", comp),), True, False),
    ]
    if friction is not None:
        fr = os.fspath(friction)
        runs.append(ValidationRun("cpa-friction", "cpa", cp + (("input_friction", fr),), False, True))
        runs.append(
            ValidationRun("cpa-both", "cpa", cp + (("compensator", comp), ("input_friction", fr)), True, True)
        )
    if ratio_feedback:
        fb = (("ratio_feedback", True),)
        runs.append(ValidationRun("staircase-feedback", "staircase", st + (("compensator", comp),) + fb, True, False, True))
        fr_opt = () if friction is None else (("input_friction", os.fspath(friction)),)
        runs.append(ValidationRun("cpa-feedback", "cpa", cp + (("compensator", comp),) + fr_opt + fb, True,
                                  friction is not None, True))
    return tuple(runs)


def planned_validation_bytes(
    runs: Sequence[ValidationRun],
    control_period_s: float,
    truth_keys: Sequence[str] = (),
    counter_bits: int = 32,
) -> int:
    """Most bytes the datasets of ``runs`` take together (``run_loop.planned_dataset_bytes`` each).

    A run whose compensator or friction document is not written yet (a pipeline that checks
    the space before it fits) is sized by its plan without that document: the documents plug
    into the control and change neither the plan's duration nor its logged columns.
    """
    from dhcvt.acquisition.run_loop import planned_dataset_bytes

    return sum(planned_dataset_bytes(_plan_for_sizing(r), control_period_s, truth_keys,
                                     counter_bits=counter_bits) for r in runs)


#: Plan options that name a document the control loads (absent until its fit has written it).
PLUG_IN_OPTIONS = ("compensator", "input_friction")


def _plan_for_sizing(run: ValidationRun) -> Any:
    """The plan of ``run``, without the plug-in documents that do not exist yet."""
    from dhcvt.acquisition.plans import make_plan

    options = {k: v for k, v in run.options
               if k not in PLUG_IN_OPTIONS or not isinstance(v, str | os.PathLike) or Path(v).is_file()}
    return make_plan(run.plan, **options)


def _require_validation_space(out: Path, runs: Sequence[ValidationRun], rig: Any,
                              truth_channels: Sequence[str] | None | str) -> None:
    """Refuse the validation (before the first run) when its datasets may not fit under ``out``."""
    from dhcvt.acquisition.rig import SIMULATOR_TRUTH_CHANNELS
    from dhcvt.datasets.space import require_free_space

    if isinstance(truth_channels, str):  # "energy": at most these (fewer on a rig without them)
        keys: Sequence[str] = ENERGY_TRUTH_CHANNELS
    elif truth_channels is None:
        keys = tuple(getattr(rig, "truth_channels", SIMULATOR_TRUTH_CHANNELS))
    else:
        keys = truth_channels
    bits = max(int(spec.counter_bits) for spec in rig.encoders.values())
    need = planned_validation_bytes(runs, float(rig.control_period_s), keys, bits)
    require_free_space(out / "datasets", need, what=f"the {len(runs)} validation datasets")


def _run_one(run: ValidationRun, path: Path, backend: str, rig: str | None, seed: int, address: str | None,
             key_file: str | None, truth_channels: Sequence[str] | None | str, progress: bool,
             space_of: Sequence[ValidationRun] = (), on_start: Callable[[str], None] | None = None) -> str:
    """One validation run on a rig of its own; its status as recorded (``status: reason``).
    With ``space_of``, first refuse when the datasets of those runs may not fit beside ``path``;
    then ``on_start(label)``, then the run."""
    from dhcvt.acquisition.backends import make_rig
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.run_loop import run_plan

    rig_obj = make_rig(backend, rig=rig, seed=seed, address=address, key_file=key_file)
    try:
        if space_of:
            _require_validation_space(path.parent.parent, space_of, rig_obj, truth_channels)
        if on_start is not None:
            on_start(run.label)
        plan = make_plan(run.plan, **dict(run.options))
        truth = truth_channels
        if isinstance(truth, str) and truth == "energy":
            served = set(getattr(rig_obj, "truth_channels", ()))  # a simulator behind serve-sim has them
            truth = ENERGY_TRUTH_CHANNELS if backend == "sim" or set(ENERGY_TRUTH_CHANNELS) <= served else ()
        result = run_plan(rig_obj, plan, path, progress=progress, truth_channels=truth)
    finally:
        rig_obj.close()
    return result.status if result.reason is None else f"{result.status}: {result.reason}"


def _run_and_read(run: ValidationRun, path: Path, *args: Any) -> tuple[str, Any]:
    """:func:`_run_one` in a worker, then its dataset read back there as the evaluation reads
    it (:func:`dhcvt.validation.evaluate.load_for_evaluation`): (status, dataset). The parent
    then has each dataset as its run ends, without parsing it itself."""
    from dhcvt.validation.evaluate import load_for_evaluation

    status = _run_one(run, path, *args)
    return status, load_for_evaluation(path)


class ValidationQueue:
    """Validation runs of one output directory, started on an executor as their inputs are ready.

    :func:`run_validation` starts every run and collects them; a pipeline that writes the
    compensator and friction documents itself can start the runs that need neither (and the
    ones that need only the friction) while it still fits, then :meth:`finish` (same datasets,
    metrics and order as :func:`run_validation`).

    Parameters
    ----------
    out_dir : path-like
        New directory; gets ``datasets/<label>``, ``metrics.json`` and the figures.
    runs : sequence of ValidationRun
    backend, rig, seed, address, key_file, truth_channels, progress, check_space
        As for :func:`run_validation`.
    executor : concurrent.futures.Executor, optional
        Worker processes (:func:`dhcvt.validation.workers.worker_pool`); without one every run
        runs in :meth:`finish`, one after the other, in this process.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        runs: Sequence[ValidationRun],
        *,
        backend: str = "sim",
        rig: str | None = None,
        seed: int = 0,
        address: str | None = None,
        key_file: str | None = None,
        truth_channels: Sequence[str] | None | str = "energy",
        progress: bool = False,
        check_space: bool = True,
        executor: Executor | None = None,
    ) -> None:
        from dhcvt.acquisition.backends import make_rig
        from dhcvt.datasets.storage import make_directory

        self.out = Path(out_dir)
        self.runs = tuple(runs)
        self.executor = executor
        self._check_space = check_space
        make_directory(self.out / "datasets", what="the validation's dataset directory")
        self._jobs = {run.label: (run, self.out / "datasets" / run.label, backend, rig, seed, address, key_file,
                                  truth_channels, progress) for run in self.runs}
        self._futures: dict[str, Future[tuple[str, Any]]] = {}
        # start() is called from the pipeline's thread and from futures' done-callbacks (the
        # executor's thread): the check of what has started and the submission are one step
        self._starting = threading.Lock()
        if executor is not None and check_space:  # before any run starts, on a rig of its own
            rig_obj = make_rig(backend, rig=rig, seed=seed, address=address, key_file=key_file)
            try:
                _require_validation_space(self.out, self.runs, rig_obj, truth_channels)
            finally:
                rig_obj.close()

    def start(self, labels: Sequence[str] | None = None, *, when_idle: bool = False) -> None:
        """Submit the runs ``labels`` (default: every run not yet started), the longest first.

        With ``when_idle`` they run only when no urgent job waits
        (:meth:`dhcvt.validation.workers.JobQueue.submit_when_idle`, where the executor has it).
        Without an executor this does nothing: :meth:`finish` runs them.
        """
        if self.executor is None:
            return
        from dhcvt.acquisition.plans import make_plan
        from dhcvt.validation.workers import submit_longest_first

        with self._starting:
            wanted = [label for label in (labels if labels is not None else self._jobs) if label not in self._futures]
            unknown = [label for label in wanted if label not in self._jobs]
            if unknown:
                raise InvalidParameterError(
                    f"runs: no validation run labelled {unknown[0]!r}; expected one of {list(self._jobs)}")
            chosen = [self._jobs[label][0] for label in wanted]
            futures = submit_longest_first(self.executor, _run_and_read, [self._jobs[label] for label in wanted],
                                           [make_plan(r.plan, **dict(r.options)).duration_s() for r in chosen],
                                           when_idle=when_idle)
            self._futures.update(zip(wanted, futures, strict=True))

    def finish(
        self,
        *,
        on_run: Callable[[str], None] | None = None,
        figures: bool = True,
    ) -> ValidationResult:
        """Run (or collect) every run, in the order of ``runs``; each dataset is read back as its
        run ends (in the worker that ran it, where there is an executor), then the metrics, checks
        and figures (:func:`dhcvt.validation.evaluate.evaluate_datasets`)."""
        from dhcvt.validation.evaluate import evaluate_datasets, load_for_evaluation

        statuses: dict[str, str] = {}
        loaded: dict[str, Any] = {}
        self.start()
        for index, (label, job) in enumerate(self._jobs.items()):
            if self.executor is None:
                space_of = self.runs if self._check_space and index == 0 else ()
                statuses[label] = _run_one(*job, space_of=space_of, on_start=on_run)
                loaded[label] = load_for_evaluation(job[1])
            else:
                if on_run is not None:
                    on_run(label)
                statuses[label], loaded[label] = self._futures[label].result()
        by_label = {run.label: run for run in self.runs}
        return evaluate_datasets(
            {label: str(job[1]) for label, job in self._jobs.items()}, self.out, figures=figures, statuses=statuses,
            compensation={label: (r.hysteresis_compensation, r.friction_compensation) for label, r in by_label.items()},
            feedback={label: r.ratio_feedback for label, r in by_label.items()},
            title="dhcvt validate: staircase and CPA runs, compensation off and on", executor=self.executor,
            loaded=loaded,
        )


def run_validation(
    out_dir: str | os.PathLike[str],
    *,
    compensator: str | os.PathLike[str],
    friction: str | os.PathLike[str] | None = None,
    backend: str = "sim",
    rig: str | None = None,
    seed: int = 0,
    address: str | None = None,
    key_file: str | None = None,
    runs: Sequence[ValidationRun] | None = None,
    staircase_options: Mapping[str, Any] | None = None,
    cpa_options: Mapping[str, Any] | None = None,
    ratio_feedback: bool = False,
    progress: bool = True,
    figures: bool = True,
    truth_channels: Sequence[str] | None = "energy",
    on_run: Callable[[str], None] | None = None,
    check_space: bool = True,
    executor: Executor | None = None,
) -> ValidationResult:
    """Run the validation experiments, write their datasets, metrics and figures.

    Parameters
    ----------
    out_dir : path-like
        New directory; gets ``datasets/<label>``, ``metrics.json`` and the figures.
    compensator : path-like
        Compensator document (``dhcvt fit hysteresis``).
    friction : path-like, optional
        Friction document (``dhcvt fit friction``) for the input-motor feed-forward.
    backend, rig, seed, address, key_file
        As for ``dhcvt acquire``; every run uses the same seed. Without ``rig`` the simulator runs
        ``as-built`` and a remote target's rig parameters come from its handshake, or each dataset
        records them as unknown (never the simulator's).
    runs : sequence of ValidationRun, optional
        Default :func:`default_runs`.
    staircase_options, cpa_options : mapping, optional
        Plan options for a shortened variant (tests, quick demo).
    ratio_feedback : bool
        Add the ``staircase-feedback`` and ``cpa-feedback`` runs (feed-forward + ratio feedback,
        report §6.2 rec. 1) beside the feed-forward-only runs.
    truth_channels : sequence of str, None or ``"energy"``
        Truth channels to log on the simulator: ``"energy"`` (default) logs the friction
        torques and velocities for the energy check of CPA runs (:func:`friction_energy_check`;
        the metrics themselves never read truth), ``()`` none, ``None`` all. Ignored on other
        backends, which report no truth.
    on_run : callable, optional
        Called with each label before its run (progress reporting).
    check_space : bool
        Before the first run moves the rig, refuse (:class:`~dhcvt.datasets.errors.InsufficientSpaceError`)
        when the file system of ``out_dir`` has less free space than the datasets may need
        (:func:`planned_validation_bytes`); ``False`` skips the check.
    executor : concurrent.futures.Executor, optional
        Run the runs in these worker processes (:func:`dhcvt.validation.workers.worker_pool`;
        each run has its own rig with the same seed, so the datasets are those of runs one
        after the other), and draw the figures there; ``on_run`` is then called as each run's
        result is collected.
        Default: one after the other in this process. Only for backends that serve several
        rigs at once (the simulator).
    """
    for path, what in ((compensator, "compensator"), (friction, "friction")):
        if path is not None and not Path(path).is_file():
            raise InvalidParameterError(f"{what}: {os.fspath(path)} is not a file")
    chosen = tuple(runs) if runs is not None else default_runs(
        compensator, friction, staircase_options=staircase_options, cpa_options=cpa_options,
        ratio_feedback=ratio_feedback,
    )
    queue = ValidationQueue(out_dir, chosen, backend=backend, rig=rig, seed=seed, address=address, key_file=key_file,
                            truth_channels=truth_channels, progress=progress, check_space=check_space,
                            executor=executor)
    return queue.finish(on_run=on_run, figures=figures)
