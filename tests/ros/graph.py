"""An in-process rclpy client for tests on a live ROS graph."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import pytest
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python

from sqpd_ros.client import ServiceTimeoutError, call_service, first_result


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

    def call(self, client, request, timeout: float = 30.0, resend_after: float = 10.0):
        """Call a service and return its response (resending a request whose response Fast DDS
        dropped, see :mod:`sqpd_ros.client`); fails the test on timeout."""
        try:
            return call_service(client, request, lambda t: self.executor.spin_once(timeout_sec=t),
                                timeout=timeout, resend_after=resend_after)
        except ServiceTimeoutError as err:
            pytest.fail(str(err))

    def send_goal(self, client, goal, feedback_callback=None, timeout: float = 30.0,
                  resend_after: float = 10.0):
        """Send an action goal and return its goal handle; fails the test on timeout.

        The goal response travels on the action's send_goal service, so Fast DDS can drop it
        like any service response (:mod:`sqpd_ros.client`; seen once in CI on the sim bridge's
        gripper, "failed to send response (timeout)"). A goal unanswered for ``resend_after``
        seconds is sent again, as a new goal: use it only where a duplicate of the goal would
        not change what the test checks.
        """
        try:
            return first_result(
                lambda: client.send_goal_async(goal, feedback_callback=feedback_callback),
                lambda t: self.executor.spin_once(timeout_sec=t), timeout=timeout,
                resend_after=resend_after, what="the action server (goal request)")
        except ServiceTimeoutError as error:
            pytest.fail(str(error))

    def parameters(self, node_name: str,
                   timeout: float = 30.0) -> dict[str, tuple[object, ParameterDescriptor]]:
        """Every parameter of node ``/node_name``, read over its parameter services (as
        ``ros2 param dump`` / ``describe`` would): name -> (value, descriptor)."""
        services = {kind: self.node.create_client(srv, f"/{node_name}/{kind}")
                    for kind, srv in (("list_parameters", ListParameters),
                                      ("get_parameters", GetParameters),
                                      ("describe_parameters", DescribeParameters))}
        for client in services.values():
            if not self.spin_until(client.service_is_ready, timeout):
                pytest.fail(f"{client.srv_name} not available within {timeout} s")
        names = list(self.call(services["list_parameters"], ListParameters.Request(),
                               timeout).result.names)
        values = self.call(services["get_parameters"], GetParameters.Request(names=names),
                           timeout).values
        descriptors = self.call(services["describe_parameters"],
                                DescribeParameters.Request(names=names), timeout).descriptors
        for client in services.values():
            self.node.destroy_client(client)
        return {name: (parameter_value_to_python(value), descriptor)
                for name, value, descriptor in zip(names, values, descriptors, strict=True)}
