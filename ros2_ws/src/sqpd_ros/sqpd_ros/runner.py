"""What every SQPD node shares: declaring a described parameter, and the `main()` skeleton."""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def declare(node: Node, name: str, default, description: str):
    """Declare parameter ``name`` with its default and description; return its value."""
    return node.declare_parameter(name, default,
                                  ParameterDescriptor(description=description)).value


def run_node(factory: Callable[[], Node], args: list[str] | None = None,
             executor_factory: Callable[[], Executor] = SingleThreadedExecutor) -> None:
    """Init rclpy, build the node with ``factory``, spin until Ctrl-C or shutdown, clean up.

    Nodes whose callbacks wait on each other (an action that waits for a timer) pass a
    ``MultiThreadedExecutor`` as ``executor_factory``.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        executor = executor_factory()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
