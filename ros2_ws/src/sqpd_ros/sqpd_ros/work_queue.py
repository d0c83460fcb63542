"""A bounded, fair compute queue: one worker thread that runs jobs slice by slice, in turn.

The dynamics server cuts every prediction into slices of bounded work
(:func:`sqpd_core.dynamics.rollout.split_request`) and submits them here as one job. The worker
runs one slice of the job at the head of the queue, then puts that job at the back, so with J
jobs queued a new job waits for at most one slice of each of them before its own first slice:
a small request is not stuck behind a large one, and a large one still finishes. One worker
thread keeps the backend single-threaded (as the physics backend needs) and leaves the ROS
executor thread free to take, validate, refuse and answer requests meanwhile.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any


class QueueFullError(RuntimeError):
    """``max_jobs`` jobs are queued or running; the message says so."""


@dataclass
class _Job:
    slices: Sequence[Callable[[], Any]]
    future: Future
    results: list[Any] = field(default_factory=list)


class FairWorkQueue:
    """Runs jobs (sequences of callables) on one thread, one slice per job in turn.

    Args:
        max_jobs: most jobs queued or running at once; :meth:`submit` refuses beyond it.
        on_done: called on the worker thread after a job's future is resolved (e.g. to wake the
            executor that waits on it); must not raise.
        name: the worker thread's name.
    """

    def __init__(self, max_jobs: int, on_done: Callable[[], None] = lambda: None,
                 name: str = "fair-work-queue") -> None:
        if max_jobs < 1:
            raise ValueError(f"max_jobs must be >= 1, got {max_jobs}")
        self._max_jobs = max_jobs
        self._on_done = on_done
        self._queue: deque[_Job] = deque()
        self._jobs = 0  # queued + running
        self._closed = False
        self._condition = threading.Condition()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def jobs(self) -> int:
        """Jobs queued or running now."""
        with self._condition:
            return self._jobs

    def submit(self, slices: Sequence[Callable[[], Any]]) -> Future:
        """Queue a job; its future resolves to the list of the slices' results, in order, or to
        the first exception a slice raised (the job's later slices are then not run). A job
        whose future is cancelled before its first slice runs is dropped.

        Raises:
            QueueFullError: ``max_jobs`` jobs are already queued or running.
            RuntimeError: the queue is closed.
        """
        if not slices:
            raise ValueError("a job needs at least one slice")
        future: Future = Future()
        with self._condition:
            if self._closed:
                raise RuntimeError("the work queue is closed")
            if self._jobs >= self._max_jobs:
                raise QueueFullError(f"busy: {self._jobs} requests are queued or running, the "
                                f"limit max_pending = {self._max_jobs}; retry later")
            self._jobs += 1
            self._queue.append(_Job(slices, future))
            self._condition.notify()
        return future

    def close(self, timeout: float | None = None) -> None:
        """Stop after the running slice; queued jobs are cancelled and a started one fails with
        RuntimeError. Waits for the thread."""
        with self._condition:
            self._closed = True
            cancelled = list(self._queue)
            self._queue.clear()
            self._condition.notify()
        for job in cancelled:
            job.future.cancel()
            self._finish(job)
        self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._condition:
                while not self._queue and not self._closed:
                    self._condition.wait()
                if self._closed:
                    return
                job = self._queue.popleft()
            if not job.results and not job.future.set_running_or_notify_cancel():
                self._finish(job)
                continue
            try:
                job.results.append(job.slices[len(job.results)]())
            except BaseException as err:  # handed to the waiting caller
                job.future.set_exception(err)
                self._finish(job)
                continue
            if len(job.results) == len(job.slices):
                job.future.set_result(job.results)
                self._finish(job)
                continue
            if not self._requeue(job):
                job.future.set_exception(RuntimeError("the work queue was closed"))
                self._finish(job)

    def _requeue(self, job: _Job) -> bool:
        """Put a started job at the back of the queue; False if the queue was closed."""
        with self._condition:
            if self._closed:
                return False
            self._queue.append(job)
            return True

    def _finish(self, job: _Job) -> None:
        with self._condition:
            self._jobs -= 1
        self._on_done()
