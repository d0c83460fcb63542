"""sqpd_ros.client.first_result: the resend loop under call_service and the tests' goal sends.

Fast DDS's dropped responses cannot be produced on demand, so the loop is driven here by a
sender whose rclpy futures complete when the test says: which attempt answers, and when.
"""

from __future__ import annotations

import time

import pytest
from rclpy.task import Future

from sqpd_ros.client import ServiceTimeoutError, first_result


class Sender:
    """Sends attempts as fresh futures; ``answer`` is the attempt (0-based) that gets a result
    once ``answer_after`` spins have passed (None: no attempt is ever answered)."""

    def __init__(self, answer: int | None, answer_after: int = 0) -> None:
        self.answer, self.answer_after = answer, answer_after
        self.futures: list[Future] = []
        self.dropped: list[Future] = []
        self.spins = 0

    def send(self) -> Future:
        self.futures.append(Future())
        return self.futures[-1]

    def spin_once(self, timeout: float) -> None:
        time.sleep(timeout)
        self.spins += 1
        if (self.answer is not None and self.answer < len(self.futures)
                and self.spins >= self.answer_after):
            self.futures[self.answer].set_result(f"response to attempt {self.answer}")


def test_an_answered_request_is_sent_once() -> None:
    sender = Sender(answer=0, answer_after=3)
    result = first_result(sender.send, sender.spin_once, timeout=5.0, resend_after=5.0,
                          what="/x", drop=sender.dropped.append)
    assert result == "response to attempt 0"
    assert len(sender.futures) == 1 and sender.dropped == []


def test_an_unanswered_request_is_resent_and_the_others_are_dropped() -> None:
    sender = Sender(answer=1)  # the first attempt's response is lost, the second's comes
    result = first_result(sender.send, sender.spin_once, timeout=5.0, resend_after=0.2,
                          what="/x", drop=sender.dropped.append)
    assert result == "response to attempt 1"
    assert len(sender.futures) == 2
    assert sender.dropped == [sender.futures[0]]


def test_the_timeout_names_the_request_and_drops_every_attempt() -> None:
    sender = Sender(answer=None)
    with pytest.raises(ServiceTimeoutError, match=r"no response from /x within 0.5 s "
                                                  r"\([3-4] attempts\)"):
        first_result(sender.send, sender.spin_once, timeout=0.5, resend_after=0.15, what="/x",
                     drop=sender.dropped.append)
    assert sender.dropped == sender.futures
