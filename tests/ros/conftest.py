"""Fixtures for tests that talk over real Fast DDS: an in-process rclpy node and node processes.

These tests need the colcon-built workspace on the path (`source env.sh`, done by `make test`).
Without rclpy they fail (a collection error), never skip: a ROS test that cannot run is a failure.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

try:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
except ImportError as err:
    raise ImportError(f"tests/ros need rclpy from the ROS 2 venv: `source env.sh` (as `make test` "
                      f"does) after `make setup`; {err}") from err

from tests.ros.graph import RosClient

PEERS = Path(__file__).parent / "peers"


class NodeProcess:
    """A node running in its own OS process; stdout/stderr go to a log file shown on failure."""

    def __init__(self, argv: list[str], log_path: Path) -> None:
        self.argv = argv
        self.log_path = log_path
        self._log = log_path.open("w")
        self.proc = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True, env=os.environ.copy())

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait(self, timeout: float) -> int:
        """Wait for the process to exit by itself; its exit status. Fails the test on timeout."""
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{self.argv[0]} still running after {timeout} s:\n{self.log()}")

    def stop(self, timeout: float = 10.0) -> int:
        if self.alive():
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout)
        self._log.close()
        return self.proc.returncode


@pytest.fixture
def launch(tmp_path: Path) -> Iterator[Callable[..., NodeProcess]]:
    """Start node processes: ``launch("dynamics_server", "--ros-args", ...)`` or a peer script.

    An installed executable name is looked up on PATH (env.sh puts install/<pkg>/lib/<pkg> there);
    a name ending in .py runs that script from tests/ros/peers with this interpreter.
    """
    started: list[NodeProcess] = []

    def _launch(executable: str, *args: str) -> NodeProcess:
        if executable.endswith(".py"):
            argv = [sys.executable, str(PEERS / executable), *args]
        else:
            path = shutil.which(executable)
            if path is None:
                pytest.fail(f"{executable} is not on PATH; build ros2_ws and `source env.sh`")
            argv = [path, *args]
        proc = NodeProcess(argv, tmp_path / f"{Path(executable).stem}-{len(started)}.log")
        started.append(proc)
        return proc

    yield _launch
    for proc in started:
        proc.stop()
        print(f"--- log of {' '.join(proc.argv)} ---\n{proc.log()}")


@pytest.fixture
def ros() -> Iterator[RosClient]:
    """An rclpy node in the test process, on its own context, with its own executor."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f"test_client_{os.getpid()}", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield RosClient(node, executor)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
