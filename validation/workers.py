"""Worker processes for the independent steps of a pipeline (the demo's runs and fits).

The demo's identification runs, its validation runs, and the cross-validation fits of its
hysteresis candidates are independent of one another: each run has its own simulated rig with
the same seed, each fit its own data. On a machine with two or more cores they run in a pool
of worker processes; the results are gathered in submission order, so what is written and
reported is the same as in one process (only the measured fit times differ).

Inside :func:`worker_pool` every process, the parent included (also with ``workers=1``), keeps
its BLAS library (numpy's, scipy's) to one thread: the fits are many small linear solves, for
which the threads of a parallel BLAS cost more than they give, with one process per core they
would only compete, and with one thread the sums come out the same whatever the number of
workers.

The workers are forked from the parent (``fork`` start method), so they start with its imported
modules and compiled kernels; where ``fork`` is not available (Windows, and macOS, where it is
not safe) everything runs in the parent, as with ``workers=1``.

The pool is a :class:`JobQueue`: it hands the workers at most one job each, the urgent jobs
first, and the jobs submitted with :meth:`JobQueue.submit_when_idle` only when no urgent job is
waiting. So a pipeline can queue work that nothing waits for yet (a run that needs no fit) at
the start, and it fills the workers while the parent does its own part (reading datasets,
refitting the chosen model, exporting) instead of delaying the jobs that the next step waits for.
"""

from __future__ import annotations

import functools
import heapq
import itertools
import multiprocessing
import os
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from contextlib import ExitStack, contextmanager
from typing import Any, TypeVar

from dhcvt.acquisition.errors import InvalidParameterError

T = TypeVar("T")

__all__ = ["JobQueue", "default_workers", "submit_longest_first", "worker_pool"]

#: Priorities of :meth:`JobQueue.submit_at`: lower runs first.
URGENT, WHEN_IDLE = 0, 1


def default_workers() -> int:
    """Worker processes to use: the cores this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - platforms without sched_getaffinity
        return max(1, os.cpu_count() or 1)


def _fork_available() -> bool:
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def _one_blas_thread() -> None:
    """Worker initialiser: one BLAS thread per process (module docstring)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1, user_api="blas")


class JobQueue(Executor):
    """An executor that feeds ``pool`` one job per worker, in order of priority, then of submission.

    Parameters
    ----------
    pool : concurrent.futures.Executor
        Where the jobs run.
    slots : int
        Jobs handed to ``pool`` at a time (its number of workers): the others wait here, so
        that an urgent job submitted later still overtakes them.
    """

    def __init__(self, pool: Executor, slots: int) -> None:
        if slots < 1:
            raise InvalidParameterError(f"slots: expected an integer >= 1, got {slots!r}")
        self._pool = pool
        self._slots = int(slots)
        self._lock = threading.Condition()
        self._waiting: list[tuple[int, int, Future[Any], Callable[..., Any], tuple[Any, ...], dict[str, Any]]] = []
        self._order = itertools.count()
        self._running = 0
        self._closed = False

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
        """``fn(*args, **kwargs)`` as an urgent job (before every job submitted when idle)."""
        return self.submit_at(URGENT, fn, *args, **kwargs)

    def submit_when_idle(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
        """``fn(*args, **kwargs)`` when no urgent job is waiting."""
        return self.submit_at(WHEN_IDLE, fn, *args, **kwargs)

    def submit_at(self, priority: int, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
        """``fn(*args, **kwargs)`` at ``priority`` (lower first; :data:`URGENT`, :data:`WHEN_IDLE`)."""
        future: Future[T] = Future()
        with self._lock:
            if self._closed:
                raise RuntimeError("JobQueue: cannot submit after shutdown")
            heapq.heappush(self._waiting, (int(priority), next(self._order), future, fn, args, kwargs))
        self._dispatch()
        return future

    def _dispatch(self) -> None:
        while True:
            with self._lock:
                if self._running >= self._slots or not self._waiting:
                    return
                _, _, future, fn, args, kwargs = heapq.heappop(self._waiting)
                if not future.set_running_or_notify_cancel():
                    continue
                self._running += 1
            try:
                job = self._pool.submit(fn, *args, **kwargs)
            except RuntimeError as exc:  # the pool is broken or shut down: the job fails, not the caller
                self._finished(future, None, exc)
                continue
            job.add_done_callback(functools.partial(self._finished, future))

    def _finished(self, future: Future[Any], job: Future[Any] | None, error: BaseException | None = None) -> None:
        if job is not None:
            error = job.exception() if not job.cancelled() else RuntimeError("JobQueue: the pool cancelled a job")
        if error is not None:
            future.set_exception(error)
        else:
            assert job is not None
            future.set_result(job.result())
        with self._lock:
            self._running -= 1
            self._lock.notify_all()
        self._dispatch()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Refuse new jobs; with ``cancel_futures`` cancel those still waiting here; then shut
        the pool down (with ``wait``, after the waiting jobs ran)."""
        with self._lock:
            self._closed = True
            if cancel_futures:
                waiting, self._waiting = self._waiting, []
                for _, _, future, *_rest in waiting:
                    future.cancel()
        if wait:
            with self._lock:
                while self._waiting or self._running:
                    self._lock.wait()
        self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)


@contextmanager
def worker_pool(workers: int | None = None) -> Iterator[JobQueue | None]:
    """A pool of ``workers`` forked processes (a :class:`JobQueue`), or ``None`` when one
    process does it all.

    Parameters
    ----------
    workers : int, optional
        Number of worker processes, >= 1 (default :func:`default_workers`). With 1, or where
        processes cannot be forked, the context gives ``None`` and the caller runs each step
        itself.

    Yields
    ------
    JobQueue or None
    """
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers or workers < 1):
        raise InvalidParameterError(f"workers: expected an integer >= 1, got {workers!r}")
    n = default_workers() if workers is None else int(workers)
    from threadpoolctl import threadpool_limits

    with ExitStack() as stack:
        stack.enter_context(threadpool_limits(1, user_api="blas"))
        if n < 2 or not _fork_available():
            yield None
            return
        pool = stack.enter_context(ProcessPoolExecutor(
            n, mp_context=multiprocessing.get_context("fork"), initializer=_one_blas_thread))
        queue = JobQueue(pool, n)
        try:
            yield queue
        except BaseException:
            queue.shutdown(wait=False, cancel_futures=True)
            raise
        queue.shutdown(wait=True)


def submit_longest_first(executor: Executor, fn: Callable[..., T], jobs: Sequence[tuple[Any, ...]],
                         cost: Sequence[float], *, when_idle: bool = False) -> list[Future[T]]:
    """``fn(*job)`` for every job, the costliest submitted first (so that no long job starts
    last and leaves the other cores idle); the futures in the order of ``jobs``.

    Parameters
    ----------
    executor : concurrent.futures.Executor
    fn : callable
    jobs : sequence of tuple
        Positional arguments of each call.
    cost : sequence of float
        Expected cost of each job (e.g. its planned duration in s), same length as ``jobs``.
    when_idle : bool
        Submit with :meth:`JobQueue.submit_when_idle` (where ``executor`` is a queue): the jobs
        run only when no urgent job waits, and the cheapest first (a job that fills an idle
        worker then holds it the shortest time from an urgent job submitted meanwhile).
    """
    if len(cost) != len(jobs):
        raise InvalidParameterError(f"cost: expected {len(jobs)} values (one per job), got {len(cost)}")
    idle = when_idle and isinstance(executor, JobQueue)
    order = sorted(range(len(jobs)), key=lambda i: float(cost[i]) if idle else -float(cost[i]))
    submit = executor.submit_when_idle if isinstance(executor, JobQueue) and idle else executor.submit
    futures = {i: submit(fn, *jobs[i]) for i in order}
    return [futures[i] for i in range(len(jobs))]
