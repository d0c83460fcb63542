"""An in-process rclpy client for tests on a live ROS graph."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node


@dataclass
class RosClient:
    """A test-side node with its own executor; spins only while a test waits on it."""

    node: Node
    executor: SingleThreadedExecutor

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``condition()`` holds (True) or ``timeout`` seconds pass (False)."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def call(self, client, request, timeout: float = 30.0):
        """Call a service and return its response; fails the test on timeout."""
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout):
            pytest.fail(f"no response from {client.srv_name} within {timeout} s")
        return future.result()
