"""Faults injected into a running task, over real Fast DDS with every node its own process
(the graph ``sqpd task`` starts, on sim time): a node is killed with SIGKILL mid-task, and
restarted or not. Each fault must end in recovery or in a clean failure with a reason, within a
bounded time, and never in motion sent on stale information. Each test prints its row of the
fault table: the fault, what happened, the time to detect or recover.

The planner's timeouts are shortened for the tests (sqpd_params.yaml has 30 s; the real cell
keeps those), so every detection is bounded by a few of them.

The graph runs on Fast DDS's UDP transport only (``sqpd_bringup/config/fastdds_udp.xml`` with
ROS_AUTOMATIC_DISCOVERY_RANGE SUBNET, under which rmw_fastrtps adds no transport of its own; as
the README's troubleshooting table advises for a graph whose nodes may be restarted): over shared
memory a node restarted after SIGKILL can take the dead one's port, and Fast DDS 2.14 removes the
old port segment while live participants still write into it (upstream eProsima/Fast-DDS issue
5053, pull request 4728). Seen in this repository's fresh-clone CI with the shared-memory profile:
a restarted recognition logged ``Failed init_port fastrtps_port25175: open_and_lock_file failed``
and published nothing for 120 s; in another run, even with ``fastdds shm clean`` after each kill,
an mpc_planner started 2 s before the sim_bridge was killed never saw the restarted bridge's
/clock in 120 s, while the other nodes received its topics.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from ament_index_python.packages import get_package_share_directory
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sqpd_bringup.cell_graph import FASTDDS_PROFILE_VARIABLE, FASTDDS_UDP_PROFILE_FILE
from trajectory_msgs.msg import JointTrajectory

from sqpd_core.cell import CellGeometry
from sqpd_interfaces.msg import SuperquadricArray
from sqpd_ros.task_trials import (
    TrialConfig,
    _Client,
    _goal,
    _Graph,
    _reset,
    _wait_graph,
    await_result,
)

pytestmark = [pytest.mark.ros, pytest.mark.sim]

#: mpc_planner's waits in these tests [s, wall].
TIMEOUTS = {"perception_timeout": 8.0, "server_timeout": 8.0, "prediction_timeout": 6.0,
            "execution_timeout": 20.0}
PLANNER = {"planner": "model", "num_samples": 30, "max_steps": 3, "prediction_attempts": 3,
           **TIMEOUTS}
BRIDGE = {"real_time_factor": 0.0, "camera_rate": 2.0, "num_objects": 3}
DYNAMICS = {"backend": "sqpdnet", "num_threads": 1}
#: Slack on top of the planner's own bound for a loaded 2-core machine [s].
SLACK = 30.0


class _Cell:
    """The graph's processes, the trial client, the arm command recorder."""

    def __init__(self, run_dir: Path) -> None:
        self.config = TrialConfig(task="singulation", trials=1, seed=0, max_steps=3,
                                  num_samples=30, object_sets=("known",), run_dir=run_dir)
        self.graph = _Graph()
        self.logs = run_dir
        run_dir.mkdir(parents=True, exist_ok=True)
        self.graph.start("sim_bridge", BRIDGE, run_dir)
        for name in ("cloud_preprocessor", "segmentation", "recognition", "push_executor"):
            self.graph.start(name, {}, run_dir)
        self.graph.start("dynamics_server", DYNAMICS, run_dir)
        self.graph.start("mpc_planner", PLANNER, run_dir)
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.client = _Client(self.context)
        #: (monotonic receive time, number of points) of each arm command
        self.trajectories: list[tuple[float, int]] = []
        self.client.node.create_subscription(
            JointTrajectory, "/panda_arm_controller/joint_trajectory",
            lambda msg: self.trajectories.append((time.monotonic(), len(msg.points))), 10)
        self.objects: list[float] = []  # monotonic receive time of each /sqpd/objects
        self.client.node.create_subscription(
            SuperquadricArray, "/sqpd/objects", lambda _: self.objects.append(time.monotonic()),
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        _wait_graph(self.client, self.config, self.graph)

    def kill(self, name: str) -> float:
        """SIGKILL ``name`` and wait for it; the monotonic time of the kill."""
        os.killpg(self.graph.processes[name].pid, signal.SIGKILL)
        killed = time.monotonic()
        self.graph.processes[name].wait(30.0)
        return killed

    def restart(self, name: str, params: dict) -> None:
        self.graph.start(name, params, self.logs)

    def restart_perception(self, name: str) -> None:
        """A perception node back, and /sqpd/objects flowing again: the next run must not
        start while the restarted node is still loading (its first step would time out)."""
        restarted = time.monotonic()
        self.restart(name, {})
        flowing = lambda: any(t > restarted for t in self.objects)  # noqa: E731
        assert self.client.spin_until(flowing, 120.0), \
            f"no /sqpd/objects after restarting {name}: {self.log(name)[-2000:]}"

    def restart_planner(self, params: dict) -> None:
        """mpc_planner with other parameters: the old server gone from the graph (its lease
        expired), then the new one up."""
        self.kill("mpc_planner")
        ready = self.client.run.server_is_ready
        assert self.client.spin_until(lambda: not ready(), 60.0), "the old server stays"
        self.restart("mpc_planner", params)
        assert self.client.spin_until(ready, 60.0), self.log("mpc_planner")

    def run_killing_mid_push(self, name: str, restart: dict | None) -> tuple[object, float]:
        """Run a task and SIGKILL ``name`` as soon as the run's first arm trajectory is out
        (mid-push), then restart it with ``restart`` (None: not). The result and the monotonic
        time of the kill; fails the test when no run sent a trajectory.

        A run can end before any trajectory (its first pushes refused by the executor's
        planning while perception moved the scene by > 2 cm: "execution_failed", seen once in
        CI): then the next scene, 3 at most.
        """
        events: dict[str, float] = {}
        seen = len(self.trajectories)

        def killer() -> None:
            if "killed" not in events and len(self.trajectories) > seen:
                events["killed"] = self.kill(name)
                if restart is not None:
                    self.restart(name, restart)

        timer = self.client.node.create_timer(0.05, killer)
        try:
            for offset in (3, 33, 63):
                result, _ = self.run(offset, lambda step: None)
                if "killed" in events:
                    break
        finally:  # pass or fail, the next test gets no killer
            self.client.node.destroy_timer(timer)
        assert "killed" in events, (f"no arm trajectory in the run: {result.reason} "
                                    f"({result.message}); {self.log(name)[-2000:]}")
        return result, events["killed"]

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text()

    def run(self, seed_offset: int, on_step) -> tuple[object, list]:
        """:meth:`run_once`; a scene the planner finds done before any push (every test here
        needs a step; seen once in CI) is replaced by the seed 10 on, 3 tries at most."""
        for offset in range(seed_offset, seed_offset + 30, 10):
            result, steps = self.run_once(offset, on_step)
            if steps or result.reason != "done":
                break
        return result, steps

    def run_once(self, seed_offset: int, on_step) -> tuple[object, list]:
        """Reset a scene, send the goal; ``on_step(step)`` after each feedback; the result."""
        cell = CellGeometry()
        _, _, truth, before = _reset(self.client, self.config, seed_offset, cell, None)
        steps: list = []

        def feedback(msg) -> None:
            steps.append((time.monotonic(), msg.feedback.step))
            on_step(msg.feedback.step)

        sent = self.client.run.send_goal_async(_goal(self.config, truth, before),
                                             feedback_callback=feedback)
        assert self.client.spin_until(sent.done, 60.0) and sent.result().accepted
        result = sent.result().get_result_async()
        assert self.client.spin_until(result.done, 900.0), "no RunTask result"
        return result.result().result, steps

    def close(self) -> None:
        self.client.destroy()
        rclpy.try_shutdown(context=self.context)
        self.graph.stop()


def _shared_memory_users(graph: _Graph) -> list[str]:
    """The graph's nodes that map a Fast DDS shared-memory segment (``/dev/shm/fastrtps_*``)."""
    return [name for name, proc in graph.processes.items()
            if "/dev/shm/fastrtps_" in Path(f"/proc/{proc.pid}/maps").read_text()]


@pytest.fixture(scope="module")
def cell(tmp_path_factory) -> Iterator[_Cell]:
    with pytest.MonkeyPatch.context() as env:  # the nodes inherit it (see the module docstring)
        env.setenv(FASTDDS_PROFILE_VARIABLE, str(Path(get_package_share_directory(
            "sqpd_bringup")) / "config" / FASTDDS_UDP_PROFILE_FILE))
        env.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")  # LOCALHOST adds shared memory
        c = _Cell(tmp_path_factory.mktemp("faults"))
        try:
            assert not _shared_memory_users(c.graph), "the UDP-only profile was not taken"
            yield c
        finally:
            c.close()


def test_planner_survives_a_dynamics_server_restart(cell) -> None:
    events: dict[str, float] = {}

    def on_step(step: int) -> None:
        if step == 0:  # planning the next step needs the server: take it away, bring it back
            events["killed"] = cell.kill("dynamics_server")
            cell.restart("dynamics_server", DYNAMICS)
            events["restarted"] = time.monotonic()

    result, steps = cell.run(0, on_step)
    after = [t for t, _ in steps if t > events["restarted"]]
    assert after, f"no step after the restart: {result.reason} ({result.message})"
    assert result.reason in ("done", "max_steps"), f"{result.reason}: {result.message}"
    print(f"FAULT dynamics_server SIGKILL + restart after step 0: recovered, next step "
          f"{after[0] - events['killed']:.1f} s after the kill; run ended {result.reason}")


def test_planner_fails_cleanly_without_dynamics_server(cell) -> None:
    events: dict[str, float] = {}

    def on_step(step: int) -> None:
        if step == 0:
            events["killed"] = cell.kill("dynamics_server")

    result, steps = cell.run(1, on_step)
    detected = time.monotonic() - events["killed"]
    assert result.reason == "dynamics_unavailable", f"{result.reason}: {result.message}"
    assert "/sqpd/predict_push" in result.message
    bound = TIMEOUTS["server_timeout"] + 3 * TIMEOUTS["prediction_timeout"] + SLACK
    assert detected < bound, detected
    # The push under way when the server died may still finish its own motions (push, then
    # return home); no new push starts.
    assert len(steps) == 1, steps
    print(f"FAULT dynamics_server SIGKILL after step 0, not restarted: failed cleanly "
          f"({result.reason}: {result.message}) {detected:.1f} s after the kill")
    cell.restart("dynamics_server", DYNAMICS)
    assert cell.client.spin_until(cell.client.predict.service_is_ready, 120.0), \
        cell.log("dynamics_server")[-2000:]


@pytest.mark.parametrize("node", ["cloud_preprocessor", "segmentation", "recognition"])
def test_a_dead_perception_node_stops_the_planner(cell, node: str) -> None:
    # No scene clouds, segments or objects -> no fresh /sqpd/objects: the planner must not push
    # on old ones (cloud_preprocessor dead is the camera falling silent).
    events: dict[str, float] = {}

    def on_step(step: int) -> None:
        if step == 0:
            events["killed"] = cell.kill(node)

    result, steps = cell.run(2, on_step)
    assert "killed" in events, f"the run ended before step 0: {result.reason} ({result.message})"
    detected = time.monotonic() - events["killed"]
    assert result.reason == "perception_timeout", f"{result.reason}: {result.message}"
    assert len(steps) == 1, "a push was planned without a fresh observation"
    assert detected < TIMEOUTS["perception_timeout"] + TIMEOUTS["execution_timeout"] + SLACK
    print(f"FAULT {node} SIGKILL after step 0: failed cleanly ({result.reason}: "
          f"{result.message}) {detected:.1f} s after the kill")
    cell.restart_perception(node)


def test_push_executor_death_mid_push_ends_the_run_with_a_reason(cell) -> None:
    # A long execution timeout: the planner must notice the executor leaving the graph (DDS
    # drops a dead participant's endpoints after its lease) well before it.
    cell.restart_planner(PLANNER | {"execution_timeout": 120.0})
    killed: float | None = None
    try:
        result, killed = cell.run_killing_mid_push("push_executor", None)
        detected = time.monotonic() - killed
    finally:  # pass or fail, the next test gets the graph back
        if killed is not None:
            cell.restart("push_executor", {})
        cell.restart_planner(PLANNER)
    assert result.reason == "execution_failed", f"{result.reason}: {result.message}"
    assert "left the graph" in result.message, result.message
    assert detected < 60.0, detected  # the participant lease (20 s) plus slack; not 120 s
    print(f"FAULT push_executor SIGKILL mid-push: failed cleanly ({result.reason}: "
          f"{result.message}) {detected:.1f} s after the kill")


def test_a_sim_bridge_restart_mid_task_is_detected(cell) -> None:
    # A new simulation restarts /clock at 0 (and drops another scene): the run must end, not
    # wait for an observation or a push result "after" a time its clock will not reach for
    # minutes. The bridge dies mid-push; the planner's waits are made long (120 s) so that the
    # restarted bridge's start-up on a loaded machine (over 20 s once in CI) cannot end the
    # run first with a timeout: only the clock's jump back, once the new /clock comes, can.
    cell.restart_planner(PLANNER | {"perception_timeout": 120.0, "execution_timeout": 120.0})
    try:
        result, killed = cell.run_killing_mid_push("sim_bridge", BRIDGE)
        detected = time.monotonic() - killed
    finally:
        cell.restart_planner(PLANNER)
    assert result.reason == "clock_jumped", f"{result.reason}: {result.message}"
    # No motion on the old scene reached the new simulation: after the kill only the
    # executor's stop (a one-point trajectory that holds the arm, sent on the planner's
    # cancel) may come.
    after = [points for t, points in cell.trajectories if t > killed]
    assert all(points == 1 for points in after), after
    print(f"FAULT sim_bridge SIGKILL + restart mid-push: failed cleanly ({result.reason}: "
          f"{result.message}) {detected:.1f} s after the kill")


def test_a_dead_mpc_planner_ends_the_clients_wait(cell) -> None:
    # The RunTask client of sqpd task / sqpd demo must not wait out its timeout (an hour) for
    # a result that will never come: the server leaving the graph ends the wait.
    _, _, truth, before = _reset(cell.client, cell.config, 5, CellGeometry(), None)
    sent = cell.client.run.send_goal_async(_goal(cell.config, truth, before))
    assert cell.client.spin_until(sent.done, 60.0) and sent.result().accepted
    killed = cell.kill("mpc_planner")
    with pytest.raises(RuntimeError, match="left the graph"):
        await_result(cell.client, sent.result().get_result_async(), 900.0)
    detected = time.monotonic() - killed
    assert detected < 60.0, detected  # Fast DDS's participant lease (20 s) plus slack
    print(f"FAULT mpc_planner SIGKILL mid-task: the RunTask client stopped waiting "
          f"{detected:.1f} s after the kill")
    cell.restart("mpc_planner", PLANNER)
