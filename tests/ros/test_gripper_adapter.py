"""sqpd_franka_adapter's gripper_adapter over real Fast DDS, against a franka_gripper stand-in
(tests/ros/peers/franka_gripper_stand_in.py: franka_msgs' move / grasp / joint_states).

Needs franka_msgs and the built adapter, which only the `real` image of docker/ (or a machine
with franka_ros2) has: elsewhere the module is skipped, with the reason. Checked: a move
reaches its width, a grasp of an object succeeds at the object's width and is measured there, a
grasp on nothing aborts with franka_gripper's error, a goal outside the hand is rejected, a
cancel ends CANCELED, and a newer goal preempts the running one.
"""

from __future__ import annotations

import shutil

import pytest

pytest.importorskip("franka_msgs", reason="franka_msgs (franka_ros2) is not installed here")
if shutil.which("gripper_adapter") is None:
    pytest.skip("sqpd_franka_adapter is not built (COLCON_IGNORE without franka_msgs)",
                allow_module_level=True)

from action_msgs.msg import GoalStatus  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402

from sqpd_interfaces.action import MoveGripper  # noqa: E402

pytestmark = pytest.mark.ros
ACTION = "/sqpd/gripper/move"
OBJECT = 0.05  # width of the object between the fingers [m]


@pytest.fixture
def gripper(launch, ros):
    """The adapter on a stand-in franka_gripper holding an OBJECT-wide object; a client."""
    stand_in = launch("franka_gripper_stand_in.py", "--ros-args", "-p", f"object_width:={OBJECT}")
    adapter = launch("gripper_adapter", "--ros-args", "-p", f"action:={ACTION}")
    client = ActionClient(ros.node, MoveGripper, ACTION)
    assert ros.spin_until(client.server_is_ready, 60.0), adapter.log() + stand_in.log()
    return client


def _send(ros, client, **goal):
    sent = client.send_goal_async(MoveGripper.Goal(**goal))
    assert ros.spin_until(sent.done, 30.0)
    return sent.result()


def _result(ros, handle, timeout=30.0):
    future = handle.get_result_async()
    assert ros.spin_until(future.done, timeout)
    return future.result()


def test_move_grasp_and_nothing_grasped(ros, gripper) -> None:
    handle = _send(ros, gripper, width=0.07, speed=0.05)
    assert handle.accepted
    response = _result(ros, handle)
    assert response.status == GoalStatus.STATUS_SUCCEEDED, response.result.message
    assert response.result.width == pytest.approx(0.07, abs=1e-3)

    response = _result(ros, _send(ros, gripper, width=0.049, speed=0.05, force=20.0,
                                  tolerance=0.005))
    assert response.status == GoalStatus.STATUS_SUCCEEDED, response.result.message
    assert response.result.success and response.result.width == pytest.approx(OBJECT, abs=1e-3)

    # The object stops a move to 0.02 m: franka_gripper fails it, the adapter aborts.
    response = _result(ros, _send(ros, gripper, width=0.02, speed=0.05))
    assert response.status == GoalStatus.STATUS_ABORTED
    assert "franka_gripper move failed" in response.result.message
    # A grasp expecting 0.02 m stops at the 0.05 m object: nothing grasped.
    response = _result(ros, _send(ros, gripper, width=0.02, speed=0.05, force=20.0))
    assert response.status == GoalStatus.STATUS_ABORTED and not response.result.success
    assert "franka_gripper grasp failed" in response.result.message


def test_rejects_goals_outside_the_hand(ros, gripper) -> None:
    for goal in ({"width": 0.09, "speed": 0.05}, {"width": 0.04, "speed": 0.0},
                 {"width": 0.04, "speed": 0.05, "force": -1.0}):
        assert not _send(ros, gripper, **goal).accepted, goal


def test_cancel_and_preemption(ros, gripper) -> None:
    first = _send(ros, gripper, width=0.07, speed=0.001)  # slow: still running when canceled
    assert first.accepted
    cancel = first.cancel_goal_async()
    assert ros.spin_until(cancel.done, 30.0)
    assert _result(ros, first).status == GoalStatus.STATUS_CANCELED

    slow = _send(ros, gripper, width=0.06, speed=0.001)
    newer = _send(ros, gripper, width=0.075, speed=0.05)
    old = _result(ros, slow)
    assert old.status == GoalStatus.STATUS_ABORTED
    assert old.result.message == "preempted by a newer goal"
    response = _result(ros, newer)
    assert response.status == GoalStatus.STATUS_SUCCEEDED, response.result.message
    assert response.result.width == pytest.approx(0.075, abs=1e-3)
