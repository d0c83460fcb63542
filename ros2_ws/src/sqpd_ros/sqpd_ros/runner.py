"""What every SQPD node shares: declaring a checked, described parameter, and the `main()` loop.

Every node parameter is read once at start and is read-only afterwards. A value the node cannot
run with is refused at start: :class:`ParameterError` carries one line that names the parameter,
the value and what is allowed, and :func:`run_node` logs that line and exits with status 2 (no
traceback).
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.logging import get_logger
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

#: Exit status of a node that refused its parameters.
EXIT_BAD_PARAMETER = 2
#: How a parameter's type is named in a refusal.
_TYPE_WORDS = {bool: "true or false", int: "an integer", str: "a string",
               float: "a double (written with a decimal point)", list: "a list of doubles"}
#: How often the spin loop looks at the stop request [s] (bounds the Ctrl-C latency).
_STOP_POLL_S = 0.1


class ParameterError(ValueError):
    """A parameter value the node refuses; ``str(error)`` is the one-line reason."""

    def __init__(self, node: Node, name: str, value: object, allowed: str) -> None:
        super().__init__(f"parameter '{name}' = {value!r} refused; allowed: {allowed}")
        self.node_name = node.get_name()


def declare(node: Node, name: str, default, description: str, *,
            bounds: tuple[float, float] | None = None, choices: Sequence[str] | None = None,
            constraints: str = ""):
    """Declare the read-only parameter ``name`` and return its (checked) value.

    Args:
        node: the node that owns the parameter.
        name: parameter name.
        default: default value; its type is the parameter's type.
        description: what it is, with its unit (``ros2 param describe`` shows it).
        bounds: inclusive ``(low, high)`` of an integer or double parameter: the descriptor's
            IntegerRange / FloatingPointRange, so rclpy itself refuses values outside.
        choices: the allowed values of a string parameter (the descriptor's constraints).
        constraints: what else the value must satisfy, in words, for the descriptor; the
            caller checks it (raising :class:`ParameterError` with the same words).

    Raises:
        ParameterError: the value given at start has the wrong type, is out of ``bounds`` or
            not one of ``choices``.
    """
    descriptor = ParameterDescriptor(description=description, read_only=True,
                                     additional_constraints=constraints)
    allowed = _TYPE_WORDS[type(default)]
    if bounds is not None:
        low, high = bounds
        if isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
        else:
            descriptor.floating_point_range = [FloatingPointRange(from_value=low, to_value=high,
                                                                  step=0.0)]
        allowed += f" in [{low}, {high}]"
    if choices is not None:
        descriptor.additional_constraints = f"one of: {', '.join(choices)}"
        allowed = descriptor.additional_constraints
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except (InvalidParameterTypeException, InvalidParameterValueException):
        # rclpy refused the value and did not declare the parameter: read the refused value
        # back, with any type accepted, for the message.
        refused = node.declare_parameter(name, default,
                                         ParameterDescriptor(dynamic_typing=True)).value
        raise ParameterError(node, name, refused, f"{allowed} ({description})") from None
    if choices is not None and value not in choices:
        raise ParameterError(node, name, value, allowed)
    return value


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """Init rclpy, build the node with ``factory``, spin until SIGINT/SIGTERM, clean up.

    rclpy's own signal handlers are off: they invalidate the context at once, so a callback
    running at that moment fails (and rclpy prints "exception was never retrieved"). Here a
    signal only asks the single-threaded spin loop to stop; the loop stops between callbacks,
    then the node is destroyed and rclpy shut down, and the process exits with 0. A
    :class:`ParameterError` from ``factory`` is logged as one line and exits with status 2.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = SingleThreadedExecutor()
    try:
        node = factory()
        executor.add_node(node)
        while not stop.is_set():
            executor.spin_once(timeout_sec=_STOP_POLL_S)
    except ParameterError as err:
        get_logger(err.node_name).fatal(str(err))
        sys.exit(EXIT_BAD_PARAMETER)
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)

