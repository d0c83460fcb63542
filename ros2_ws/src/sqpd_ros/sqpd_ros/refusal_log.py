"""One log line per kind of refusal per period: a node that refuses a stream of bad messages
says why without flooding its terminal (several kinds share no throttle, unlike rclpy's
per-call-site ``throttle_duration_sec``)."""

from __future__ import annotations

import time

from rclpy.impl.rcutils_logger import RcutilsLogger


class RefusalLog:
    """Logs a line unless one of the same kind went out less than ``period`` [s] ago."""

    def __init__(self, logger: RcutilsLogger, period: float) -> None:
        self._logger = logger
        self._period = period
        self._last: dict[str, float] = {}  # kind -> time.monotonic() of its last line [s]

    def log(self, kind: str, text: str, *, warn: bool = True) -> None:
        now = time.monotonic()
        last = self._last.get(kind)
        if last is not None and now - last < self._period:
            return
        self._last[kind] = now
        # Two call sites: rclpy refuses one call site logging at two severities ("Logger
        # severity cannot be changed between calls"), which killed a node at its first info
        # line after a warning.
        if warn:
            self._logger.warn(text)
        else:
            self._logger.info(text)
