"""What every SQPD node shares: declaring a checked, described parameter, and the `main()` loop.

Every node parameter is read once at start and is read-only afterwards. A value the node cannot
run with is refused at start: :class:`ParameterError` carries one line that names the parameter,
the value and what is allowed, and :func:`run_node` logs that line and exits with status 2 (no
traceback).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.logging import get_logger
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

#: Exit status of a node that refused its parameters.
EXIT_BAD_PARAMETER = 2
#: How a parameter's type is named in a refusal.
_TYPE_WORDS = {bool: "true or false", int: "an integer", str: "a string",
               float: "a double (written with a decimal point)", list: "a list of doubles"}
#: What rcl raises for a command line or parameter file it cannot read.
RCLError = rclpy_implementation.RCLError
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
    """Run one node as its own process: :func:`run_nodes` with ``[factory]``."""
    run_nodes([factory], args)


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None) -> None:
    """Init rclpy, build the nodes, spin each until SIGINT/SIGTERM, clean up.

    Each node gets its own single-threaded executor on its own thread, so a node runs exactly
    as it does in a process of its own (its callbacks never race each other, and a node that
    blocks in a callback, as mpc_planner does while it plans, stalls no other node). This is
    what the single-process ``cell`` executable and every per-node executable share.

    At start each node logs its resolved parameters in one line. Refused at start, logged as
    one line with exit status 2 (no traceback): a parameter value outside what the node
    allows (:class:`ParameterError`), a parameter file rcl cannot read, and a parameter in a
    file or on the command line that the node does not declare (a misspelt name would
    otherwise be ignored without a word).

    rclpy's own signal handlers are off: they invalidate the context at once, so a callback
    running at that moment fails (and rclpy prints "exception was never retrieved"). Here a
    signal only asks the spin loops to stop; each stops between callbacks, then the nodes are
    destroyed and rclpy shut down, and the process exits with 0. An exception escaping a
    callback stops every node and is raised again in the main thread.
    """
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as err:
        get_logger("sqpd").fatal(f"rcl refused to start (command line, parameter file or "
                                 f"security settings): {_rcl_reason(err)}")
        sys.exit(EXIT_BAD_PARAMETER)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    nodes: list[Node] = []
    spinners: list[_Spinner] = []
    try:
        for factory in factories:
            nodes.append(factory())
            _check_overrides(nodes[-1])
            _log_parameters(nodes[-1])
        spinners = [_Spinner(node, stop) for node in nodes]
        stop.wait()
        for spinner in spinners:
            spinner.join()
        failures = [spinner.error for spinner in spinners if spinner.error is not None]
        if failures:
            raise failures[0]
    except ParameterError as err:
        get_logger(err.node_name).fatal(str(err))
        sys.exit(EXIT_BAD_PARAMETER)
    except RCLError as err:
        get_logger("sqpd").fatal(f"parameter file refused: {_rcl_reason(err)}")
        sys.exit(EXIT_BAD_PARAMETER)
    finally:
        stop.set()
        for spinner in spinners:
            spinner.join()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class _Spinner:
    """One node's single-threaded executor, spun on its own thread until ``stop`` is set.

    An exception escaping a callback is kept in ``error`` and sets ``stop`` (every node ends).
    """

    def __init__(self, node: Node, stop: threading.Event) -> None:
        self.error: BaseException | None = None
        self._stop = stop
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(node)
        self._thread = threading.Thread(target=self._spin, name=f"spin-{node.get_name()}",
                                        daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set():
                self._executor.spin_once(timeout_sec=_STOP_POLL_S)
        except BaseException as err:  # noqa: BLE001 (handed to the main thread)
            self.error = err
            self._stop.set()

    def join(self) -> None:
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()
        self._executor.shutdown()


def _check_overrides(node: Node) -> None:
    """Refuse a parameter given for ``node`` (file or command line) that it does not declare.

    rclpy keeps the overrides aimed at a node (by its name or ``/**``) in
    ``Node._parameter_overrides`` and has no public accessor; a name there that the node never
    declared would be silently ignored.
    """
    unknown = sorted(set(node._parameter_overrides) - set(node._parameters))
    if unknown:
        raise ParameterError(node, unknown[0], node._parameter_overrides[unknown[0]].value,
                             "a parameter this node declares (see `ros2 param describe` or "
                             "sqpd_params.yaml); it has: "
                             + ", ".join(sorted(node._parameters)))


def _log_parameters(node: Node) -> None:
    """One info line with every declared parameter of ``node`` and its resolved value."""
    values = {name: param.value for name, param in sorted(node._parameters.items())}
    node.get_logger().info("parameters: " + ", ".join(
        f"{name}={list(value) if not isinstance(value, str | bool | int | float) else value!r}"
        for name, value in values.items()))


def _rcl_reason(err: RCLError) -> str:
    """The first line of rcl's message, without its source-file suffix."""
    return str(err).splitlines()[0].split(", at ")[0]


#: DDS domains a run may pick for itself: 1..232 (0 is everyone's default; 232 is the highest
#: domain id Fast DDS can map to UDP ports).
_OWN_DOMAINS = 232


def use_own_domain() -> int:
    """Give this process (and the nodes it starts) a DDS domain of its own, localhost only,
    unless ROS_DOMAIN_ID is set already: 1 + pid mod 232. Returns the domain in use.

    A command that brings up a whole graph (``sqpd task``, ``sqpd demo``, the soak) must not
    talk to another graph on the same machine or network.
    """
    if "ROS_DOMAIN_ID" not in os.environ:
        os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % _OWN_DOMAINS)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return int(os.environ["ROS_DOMAIN_ID"])


def driver_context() -> rclpy.Context:
    """An initialised rclpy context for a command that brings up node processes and drives
    them from its main thread (``sqpd task``, ``sqpd bench --plan`` / ``--soak``,
    ``sqpd record``, ``sqpd demo``); the caller shuts it down.

    rclpy's signal handlers stay off (by default a SIGINT shuts the context down under the
    driver's own wait loops; a ``sqpd task`` run once did not end on two SIGINTs with them,
    the cause not established): SIGINT raises KeyboardInterrupt in the main thread as in any
    Python program, and SIGTERM is made to do the same, whose default ends the process at once
    and leaves the node processes it started running. Either way the driver's ``finally``
    stops them.
    """
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, signal.default_int_handler)
    return context
