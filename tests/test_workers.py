"""Worker processes of the pipeline: the same results as one process, one BLAS thread each."""

from __future__ import annotations

import dataclasses
import os
import sys
import threading

import numpy as np
import pytest

from dhcvt import hysteresis as H
from dhcvt.acquisition.errors import InvalidParameterError
from dhcvt.validation.workers import default_workers, worker_pool


def _blas_threads() -> int:
    from threadpoolctl import threadpool_info

    return max(int(p["num_threads"]) for p in threadpool_info() if p["user_api"] == "blas")


def _worker_report(_: int) -> tuple[int, int]:
    return os.getpid(), _blas_threads()


def test_workers_must_be_a_positive_integer():
    for bad in (0, -1, 1.5, True):
        with pytest.raises(InvalidParameterError, match="workers"):
            with worker_pool(bad):  # type: ignore[arg-type]
                pass


def test_one_worker_runs_in_this_process_with_one_blas_thread():
    with worker_pool(1) as pool:
        assert pool is None
        assert _blas_threads() == 1


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="worker processes are forked on Linux only")
def test_pool_runs_in_other_processes_with_one_blas_thread_each():
    assert default_workers() >= 1
    with worker_pool(2) as pool:
        assert pool is not None
        reports = list(pool.map(_worker_report, range(4)))
        assert _blas_threads() == 1
    assert all(pid != os.getpid() for pid, _ in reports)
    assert {threads for _, threads in reports} == {1}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="worker processes are forked on Linux only")
def test_model_choice_in_workers_equals_the_choice_in_one_process(rng):
    """Cross-validation fits spread over worker processes: every score and the chosen model's
    parameters are those of the same fits in this process (fit times aside)."""
    t = np.linspace(0.0, 1.0, 3000)
    u = 2.0 * (1 - 0.6 * t) * np.sin(2 * np.pi * 4 * t)
    g = H.Envelope("tanh", (1.5, 0.6, 0.2, 0.0))
    truth = H.GeneralizedPIParameters(g, g, (0.0, 0.1, 0.3), (1.0, 0.4, 0.3))
    y = truth.evaluate(u, truth.virgin_state(u[0])) + rng.normal(0.0, 1e-4, u.size)
    cands = (H.Candidate("pi", (("n_operators", 8),)), H.Candidate("pi", (("n_operators", 16),)),
             H.Candidate("generalized-pi", (("n_operators", 6),)))
    starts = [1500]
    with worker_pool(1):
        alone = H.select_model(u, y, candidates=cands, record_starts=starts, check="ignore")
    with worker_pool(2) as pool:
        spread = H.select_model(u, y, candidates=cands, record_starts=starts, check="ignore", executor=pool)

    def scores(sel: H.ModelSelection) -> list[dict[str, object]]:
        return [{k: v for k, v in dataclasses.asdict(r).items() if k != "fit_time_s"} for r in sel.results]

    assert scores(spread) == scores(alone)
    assert spread.chosen == alone.chosen and spread.reason == alone.reason
    assert spread.model.parameters_ == alone.model.parameters_


def _record(name: str, order: list[str], gate: threading.Event | None = None) -> str:
    if gate is not None:
        assert gate.wait(10.0)
    order.append(name)
    return name


def test_job_queue_runs_urgent_jobs_before_the_jobs_that_wait_for_an_idle_worker():
    # One slot, held by a job until the gate opens; meanwhile two jobs for an idle worker and then
    # one urgent job are submitted: the urgent one runs next, then the others in submission order.
    from concurrent.futures import ThreadPoolExecutor

    from dhcvt.validation.workers import JobQueue

    order: list[str] = []
    gate = threading.Event()
    with ThreadPoolExecutor(1) as threads:
        queue = JobQueue(threads, 1)
        first = queue.submit(_record, "first", order, gate)
        idle = [queue.submit_when_idle(_record, name, order) for name in ("idle-a", "idle-b")]
        urgent = queue.submit(_record, "urgent", order)
        assert order == [] and not urgent.done()
        gate.set()
        assert [f.result(10.0) for f in (first, urgent, *idle)] == ["first", "urgent", "idle-a", "idle-b"]
        queue.shutdown()
    assert order == ["first", "urgent", "idle-a", "idle-b"]


def _fail(message: str) -> None:
    raise InvalidParameterError(message)


def test_job_queue_passes_errors_on_and_refuses_jobs_after_shutdown():
    from concurrent.futures import ThreadPoolExecutor

    from dhcvt.validation.workers import JobQueue

    with ThreadPoolExecutor(2) as threads:
        queue = JobQueue(threads, 2)
        failed = queue.submit(_fail, "no such plan")
        with pytest.raises(InvalidParameterError, match="no such plan"):
            failed.result(10.0)
        queue.shutdown()
        with pytest.raises(RuntimeError, match="after shutdown"):
            queue.submit(_fail, "late")


def test_cheapest_first_for_an_idle_worker_longest_first_otherwise():
    from concurrent.futures import ThreadPoolExecutor

    from dhcvt.validation.workers import JobQueue, submit_longest_first

    for when_idle, expected in ((False, ["long", "mid", "short"]), (True, ["short", "mid", "long"])):
        order: list[str] = []
        with ThreadPoolExecutor(1) as threads:
            queue = JobQueue(threads, 1)
            jobs = [(name, order) for name in ("mid", "long", "short")]
            futures = submit_longest_first(queue, _record, jobs, [2.0, 3.0, 1.0], when_idle=when_idle)
            assert [f.result(10.0) for f in futures] == ["mid", "long", "short"]  # in the order of the jobs
            queue.shutdown()
        assert order == expected
