"""Calling a service robustly from a node that spins its own executor.

Fast DDS can drop a service response: when the server answers before discovery has matched the
client's response reader, rmw_fastrtps waits briefly, then gives up ("failed to send response
(timeout): client will not receive response"; rmw_fastrtps PR #467). ``service_is_ready`` only
says the *request* path is matched, so on a loaded machine the first call after start-up can be
lost. The remedy a client has is to send the request again; every caller here uses services whose
requests are idempotent (a prediction, a seeded scene reset, parameter reads).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.client import Client
from rclpy.task import Future


class ServiceTimeoutError(TimeoutError):
    """No response within the overall timeout, after every resend."""


def first_result(send: Callable[[], Future], spin_once: Callable[[float], None], *,
                 timeout: float, resend_after: float, what: str,
                 drop: Callable[[Future], None] | None = None) -> Any:
    """Call ``send`` and spin until one of its futures is done; call it again every
    ``resend_after`` seconds.

    Args:
        send: sends the request once and returns its future (a service call, an action's
            goal request).
        spin_once: spins the executor once, with a timeout [s] argument.
        timeout: overall limit [s].
        resend_after: a request unanswered this long [s] is sent again.
        what: names the request in the timeout's message.
        drop: forgets a future no longer waited on (a service client's pending request).

    Returns:
        The result of the first future done.

    Raises:
        ServiceTimeoutError: no future was done within ``timeout``.
    """
    deadline = time.monotonic() + timeout
    futures = [send()]
    resend_at = time.monotonic() + resend_after
    while True:
        done = next((f for f in futures if f.done()), None)
        now = time.monotonic()
        if done is not None or now > deadline:
            if drop is not None:
                for other in futures:
                    if other is not done:
                        drop(other)
            if done is not None:
                return done.result()
            raise ServiceTimeoutError(f"no response from {what} within {timeout} s "
                                      f"({len(futures)} attempts)")
        if now > resend_at:
            futures.append(send())
            resend_at = now + resend_after
        spin_once(0.05)


def call_service(client: Client, request: Any, spin_once: Callable[[float], None], *,
                 timeout: float, resend_after: float = 10.0) -> Any:
    """Send ``request`` and spin until a response comes; resend every ``resend_after`` seconds
    (:func:`first_result`).

    Args:
        client: the service client.
        request: the request message (sent unchanged on every attempt).
        spin_once: spins the client's executor once, with a timeout [s] argument.
        timeout: overall limit [s].
        resend_after: a request unanswered this long [s] is sent again; pick it above the
            service's worst compute time, so a slow answer is not mistaken for a lost one.

    Returns:
        The first response that arrives (to any of the attempts).

    Raises:
        ServiceTimeoutError: nothing arrived within ``timeout``.
    """
    return first_result(lambda: client.call_async(request), spin_once, timeout=timeout,
                        resend_after=resend_after, what=client.srv_name,
                        drop=client.remove_pending_request)
