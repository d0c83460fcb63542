"""push_executor when the arm's joint states fall silent mid-motion (a frozen driver, a lost
link), over real Fast DDS: the test plays the arm's /joint_states, lets a push start, then stops
them. The executor must stop the arm within a bounded time (a one-point hold where the
trajectory had the arm), abort the goal with the reason, and refuse new motion until the joint
states are fresh again.
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
from geometry_msgs.msg import Point
from rclpy.action import ActionClient
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from sqpd_core.cell import DEFAULT_CAPTURE_JOINTS, CellGeometry
from sqpd_core.kinematics import arm_model
from sqpd_interfaces.action import ExecutePush
from sqpd_interfaces.msg import Push

pytestmark = pytest.mark.ros

ARM = arm_model("panda")
CELL = CellGeometry()
#: The executor's default max_joint_state_age [s] (sqpd_params.yaml).
MAX_AGE = 0.5
#: Joint-state period of the played arm [s] (franka's joint_state_broadcaster runs at 60 Hz+).
STATE_PERIOD = 1 / 60
#: A push in the middle of the workspace, 2 cm above the table.
PUSH = Push(start=Point(x=0.40, y=0.0, z=CELL.table_z + 0.02), yaw=0.0, distance=0.1)


def test_silent_joint_states_stop_the_arm_and_abort_the_push(launch, ros) -> None:
    executor = launch("push_executor")
    playing = {"on": True, "last": 0.0}
    trajectories: list[tuple[float, JointTrajectory]] = []
    publisher = ros.node.create_publisher(JointState, "/joint_states", 10)
    names = [*ARM.joint_names, "panda_finger_joint1", "panda_finger_joint2"]

    def play() -> None:
        if playing["on"]:
            publisher.publish(JointState(name=names,
                                         position=[*DEFAULT_CAPTURE_JOINTS, 0.0, 0.0]))
            playing["last"] = time.monotonic()

    ros.node.create_timer(STATE_PERIOD, play)
    ros.node.create_subscription(JointTrajectory, "/panda_arm_controller/joint_trajectory",
                                 lambda m: trajectories.append((time.monotonic(), m)), 10)
    client = ActionClient(ros.node, ExecutePush, "/sqpd/execute_push")
    assert ros.spin_until(client.server_is_ready, 60.0), executor.log()
    ros.spin_until(lambda: False, 1.0)  # the executor has fresh joint states

    sent = client.send_goal_async(ExecutePush.Goal(push=PUSH))
    assert ros.spin_until(sent.done, 30.0) and sent.result().accepted
    result = sent.result().get_result_async()
    assert ros.spin_until(lambda: trajectories or result.done(), 60.0), executor.log()
    assert not result.done(), f"the push did not start: {result.result().result.message}"
    push_trajectory = trajectories[0][1]
    ros.spin_until(lambda: False, 0.5)  # the arm is "moving" (its states say it is not)
    playing["on"] = False
    silent_from = playing["last"]
    assert ros.spin_until(result.done, 30.0), executor.log()
    detected_s = time.monotonic() - silent_from

    outcome = result.result().result
    assert not outcome.success
    assert outcome.message.startswith("stale /joint_states: none for"), outcome.message
    # The stop goes out on the trajectory topic as the result goes out: either may come first.
    assert ros.spin_until(lambda: len(trajectories) >= 2, 10.0), "no stop trajectory"
    ros.spin_until(lambda: False, 0.5)
    stops = trajectories[1:]
    assert len(stops) == 1, f"expected one stop trajectory, got {len(stops)}"
    stop_at, stop = stops[0]
    # How long the executor had seen no joint state when it stopped the arm (its message).
    # On a loaded machine the played states may already have stalled before the test stopped
    # them: that is a silence too, and it must be caught the same way.
    silent_s = float(re.search(r"none for ([0-9.]+) s", outcome.message).group(1))
    assert len(stop.points) == 1 and not any(stop.points[0].velocities)
    # The hold lies on the push trajectory's path (between its first and last joints).
    planned = np.array([p.positions for p in push_trajectory.points])
    hold = np.array(stop.points[0].positions)
    assert np.all(hold >= planned.min(axis=0) - 1e-9) and np.all(hold <= planned.max(axis=0)
                                                                 + 1e-9)
    print(f"joint states silent {silent_s:.3f} s when the executor stopped the arm; stop "
          f"received {stop_at - silent_from:.3f} s and the abort {detected_s:.3f} s after the "
          f"test's last joint state (max_joint_state_age {MAX_AGE} s)")
    # Bounded: the age limit plus the watch period, with room for a loaded 2-core machine.
    assert MAX_AGE < silent_s < MAX_AGE + 2.0, silent_s

    # No new motion while the joint states stay silent.
    again = client.send_goal_async(ExecutePush.Goal(push=PUSH))
    assert ros.spin_until(again.done, 30.0) and again.result().accepted
    refused = again.result().get_result_async()
    assert ros.spin_until(refused.done, 30.0)
    assert "joint_states" in refused.result().result.message
    assert len(trajectories) == 2, "motion sent on stale joint states"
