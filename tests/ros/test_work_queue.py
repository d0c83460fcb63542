"""sqpd_ros.work_queue.FairWorkQueue (plain Python, no DDS): one slice of each queued job in turn,
a bound on queued jobs, failures and cancellations confined to their job, and a clean close."""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Future

import pytest

from sqpd_ros.work_queue import FairWorkQueue, QueueFullError

TIMEOUT_S = 30.0


def _recording(log: list[str], name: str, gate: threading.Event | None = None
               ) -> Callable[[], str]:
    def run() -> str:
        if gate is not None:
            assert gate.wait(TIMEOUT_S)
        log.append(name)
        return name
    return run


def _blocked_queue(max_jobs: int, on_done: Callable[[], None] = lambda: None
                   ) -> tuple[FairWorkQueue, threading.Event, list[str], Future]:
    """A queue whose worker is held inside the first of the 3 slices of job 'a' (its future is
    returned) until ``gate`` is set; ``log`` records the slices run."""
    log: list[str] = []
    started, gate = threading.Event(), threading.Event()

    def first() -> str:
        started.set()
        assert gate.wait(TIMEOUT_S)
        log.append("a0")
        return "a0"

    queue = FairWorkQueue(max_jobs, on_done=on_done)
    job = queue.submit([first, _recording(log, "a1"), _recording(log, "a2")])
    assert started.wait(TIMEOUT_S)
    return queue, gate, log, job


def test_queued_jobs_take_turns_one_slice_each() -> None:
    queue, gate, log, _ = _blocked_queue(max_jobs=8)
    b = queue.submit([_recording(log, f"b{i}") for i in range(2)])
    c = queue.submit([_recording(log, "c0")])
    gate.set()
    assert b.result(TIMEOUT_S) == ["b0", "b1"] and c.result(TIMEOUT_S) == ["c0"]
    queue.close(TIMEOUT_S)
    # a0 was running when b and c came; then one slice each in turn; a's last slice after.
    assert log[:5] == ["a0", "b0", "c0", "a1", "b1"]


def test_more_jobs_than_the_bound_are_refused_until_one_finishes() -> None:
    done = threading.Semaphore(0)
    queue, gate, log, _ = _blocked_queue(max_jobs=2, on_done=done.release)
    queue.submit([_recording(log, "b0")])
    assert queue.jobs == 2
    with pytest.raises(QueueFullError, match=r"busy: 2 requests .* max_pending = 2"):
        queue.submit([_recording(log, "c0")])
    gate.set()
    assert done.acquire(timeout=TIMEOUT_S) and done.acquire(timeout=TIMEOUT_S)
    assert queue.jobs == 0
    assert queue.submit([_recording(log, "d0")]).result(TIMEOUT_S) == ["d0"]
    queue.close(TIMEOUT_S)
    assert "c0" not in log


def test_a_failing_slice_fails_only_its_job_and_stops_its_later_slices() -> None:
    log: list[str] = []

    def boom() -> str:
        raise RuntimeError("backend bug")

    done = threading.Semaphore(0)
    queue = FairWorkQueue(4, on_done=done.release)
    bad = queue.submit([boom, _recording(log, "bad1")])
    good = queue.submit([_recording(log, "good0"), _recording(log, "good1")])
    with pytest.raises(RuntimeError, match="backend bug"):
        bad.result(TIMEOUT_S)
    assert good.result(TIMEOUT_S) == ["good0", "good1"] and "bad1" not in log
    assert done.acquire(timeout=TIMEOUT_S) and done.acquire(timeout=TIMEOUT_S)  # both reported
    queue.close(TIMEOUT_S)
    assert queue.jobs == 0


def test_a_job_cancelled_before_it_starts_never_runs() -> None:
    queue, gate, log, _ = _blocked_queue(max_jobs=4)
    dropped = queue.submit([_recording(log, "x0")])
    kept = queue.submit([_recording(log, "y0")])
    assert dropped.cancel()
    gate.set()
    assert kept.result(TIMEOUT_S) == ["y0"]
    queue.close(TIMEOUT_S)
    assert "x0" not in log and queue.jobs == 0


def test_close_cancels_queued_jobs_and_fails_the_running_one() -> None:
    queue, gate, log, running = _blocked_queue(max_jobs=4)
    queued = queue.submit([_recording(log, "b0")])
    closer = threading.Thread(target=queue.close, args=(TIMEOUT_S,))
    closer.start()
    while not queued.cancelled():  # close() cancels what is queued at once
        closer.join(0.01)
    gate.set()  # the running slice finishes, then the worker stops
    closer.join(TIMEOUT_S)
    assert not closer.is_alive() and log == ["a0"] and queue.jobs == 0
    with pytest.raises(RuntimeError, match="closed"):
        running.result(TIMEOUT_S)
    with pytest.raises(RuntimeError, match="closed"):
        queue.submit([_recording(log, "c0")])
