"""The sim bridge node as a real ROS client sees it: Azure Kinect and franka_ros2 topics, the
franka_gripper-like gripper action and the ground-truth object poses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseArray
from rclpy.action import ActionClient
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, JointState, PointCloud2
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from sqpd_core import pointcloud2 as pc2
from sqpd_interfaces.action import MoveGripper
from sqpd_interfaces.srv import ResetScene
from sqpd_ros.conversions import cloud_buffer
from sqpd_ros.runner import EXIT_BAD_PARAMETER

pytestmark = [pytest.mark.ros, pytest.mark.sim]

ARM = [f"panda_joint{i}" for i in range(1, 8)]
TICK_RATE = 60.0  # [Hz]; 4 physics steps of 1/240 s per tick: one tick is 1/60 s of sim time


@pytest.fixture
def bridge(launch, ros):
    proc = launch("sim_bridge", "--ros-args", "-p", "num_objects:=2", "-p", "seed:=3")
    clouds, infos, states = [], [], []
    ros.node.create_subscription(PointCloud2, "/points2", clouds.append, qos_profile_sensor_data)
    ros.node.create_subscription(CameraInfo, "/depth/camera_info", infos.append,
                                 qos_profile_sensor_data)
    ros.node.create_subscription(JointState, "/joint_states", states.append, 10)
    assert ros.spin_until(lambda: clouds and infos and len(states) > 5, 60.0), proc.log()
    return proc, clouds, infos, states


def _trajectory(goal: np.ndarray, duration: float, names=ARM) -> JointTrajectory:
    point = JointTrajectoryPoint(positions=goal.tolist(), velocities=[0.0] * 7,
                                 time_from_start=Duration(sec=int(duration),
                                                          nanosec=int(duration % 1 * 1e9)))
    return JointTrajectory(joint_names=list(names), points=[point])


def test_points2_has_the_azure_kinect_layout(bridge, ros) -> None:
    proc, clouds, infos, _ = bridge
    cloud, info = clouds[-1], infos[-1]
    assert cloud.header.frame_id == "depth_camera_link" == info.header.frame_id
    assert (cloud.height, cloud.width) == (288, 320) == (info.height, info.width)
    assert [(f.name, f.offset, f.datatype, f.count) for f in cloud.fields] == [
        ("x", 0, pc2.FLOAT32, 1), ("y", 4, pc2.FLOAT32, 1), ("z", 8, pc2.FLOAT32, 1)]
    assert cloud.point_step == 16 and cloud.row_step == 16 * 320 and not cloud.is_dense
    xyz = pc2.buffer_to_xyz(cloud_buffer(cloud))
    valid = np.isfinite(xyz).all(axis=-1)
    assert valid.mean() > 0.5, "the table and objects fill most of the image"
    assert (~valid).any(), "invalid pixels are NaN, not dropped"
    assert np.isnan(xyz[~valid]).all()
    z = xyz[valid][:, 2]
    # NFOV 2x2 binned operating range along the optical z (the 1 mm point noise of appendix C.1
    # is added after the range cut)
    assert z.min() >= 0.5 - 0.005 and z.max() <= 5.46 + 0.005
    K = np.asarray(info.k).reshape(3, 3)
    # The points project back into the image (pixel edges at -0.5 and 319.5), up to the 1 mm
    # point noise: <= 1.5 px at 3 sigma at the 0.5 m minimum range (f = 252 px).
    u = K[0, 0] * xyz[valid][:, 0] / z + K[0, 2]
    assert u.min() > -0.5 - 1.5 and u.max() < 319.5 + 1.5
    # One capture, one stamp: the cloud and the camera info of a frame carry the same stamp.
    def _stamps(msgs: list) -> set:
        return {(m.header.stamp.sec, m.header.stamp.nanosec) for m in msgs}

    assert ros.spin_until(lambda: _stamps(clouds) & _stamps(infos), 30.0), (
        f"{len(clouds)} clouds, {len(infos)} camera infos, no common stamp")


def test_joint_states_rate_and_trajectory_tracking(bridge, ros) -> None:
    """/joint_states comes every physics tick: 60 per second of sim time (>= 30 Hz as franka_ros2),
    counted between camera frames (every 12th tick at the default 5 Hz camera), not timed by the
    wall clock of a loaded test machine."""
    proc, clouds, _, states = bridge
    assert states[-1].name == ARM + ["panda_finger_joint1", "panda_finger_joint2"]

    def _stamp(msg) -> int:
        return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec

    assert ros.spin_until(lambda: len(clouds) >= 4, 60.0), f"{len(clouds)} clouds"
    frames = sorted({_stamp(c) for c in clouds})[-3:]
    # The joint states up to the last frame may still be in flight when its cloud is in: wait
    # for a later one (one reliable topic arrives in order, so then every earlier one is here).
    assert ros.spin_until(lambda: _stamp(states[-1]) > frames[-1], 30.0)
    ticks = [sum(1 for m in states if a < _stamp(m) <= b)
             for a, b in zip(frames[:-1], frames[1:], strict=True)]
    # 12 per frame; a multiple of 12 where a best-effort cloud between them was not received
    assert all(t > 0 and t % 12 == 0 for t in ticks), f"joint states per camera frame: {ticks}"

    pub = ros.node.create_publisher(JointTrajectory, "/panda_arm_controller/joint_trajectory", 10)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0, 30.0)
    q0 = np.asarray(states[-1].position[:7])
    goal = q0 + np.array([0.2, -0.1, 0.15, 0.1, -0.2, 0.1, 0.3])
    pub.publish(_trajectory(goal, 1.5))

    def _at_goal() -> bool:
        return bool(np.abs(np.asarray(states[-1].position[:7]) - goal).max() < 0.01)

    assert ros.spin_until(_at_goal, 20.0), (np.asarray(states[-1].position[:7]) - goal,
                                            proc.log())

    # An invalid trajectory (a joint missing) is rejected with a logged reason; the arm holds.
    pub.publish(_trajectory(goal[:6] + 0.3, 1.0, names=ARM[:6]))
    assert ros.spin_until(lambda: "rejected joint trajectory" in proc.log(), 20.0), proc.log()
    seen = len(states)
    assert ros.spin_until(lambda: len(states) >= seen + 60, 30.0)  # one more second of sim time
    assert _at_goal()


def test_reset_scene_returns_the_ground_truth(bridge, ros) -> None:
    client = ros.node.create_client(ResetScene, "/sim/reset_scene")
    assert ros.spin_until(client.service_is_ready, 30.0)
    response = ros.call(client, ResetScene.Request(object_set="unknown", num_objects=3, seed=5),
                        timeout=60.0)
    assert response.success, response.message
    assert len(response.objects) == 3
    for obj in response.objects:
        assert obj.pose.position.z > 0.243 and min(obj.size) > 0
    bad = ros.call(client, ResetScene.Request(object_set="nope", num_objects=3, seed=5))
    assert not bad.success and "object_set" in bad.message


# ------------------------------------------------------------------ gripper and ground truth
@pytest.fixture
def sim(launch, ros):
    """A bridge whose gripper action server is up and answers this client (no camera
    subscriptions).

    ``server_is_ready`` says only that the goal *request* path is matched: Fast DDS may still
    drop the first goal response (:mod:`sqpd_ros.client`; seen in CI, where the resent goal
    then ran as a second grasp from closed fingers and opened them). So a goal the server
    refuses (width over the hand's), which moves nothing however often it is sent, is resent
    until its answer comes; after it the tests' goals are sent once (:func:`_send`).
    """
    proc = launch("sim_bridge", "--ros-args", "-p", "num_objects:=2", "-p", "seed:=3",
                  "-p", f"tick_rate:={TICK_RATE}")
    gripper = ActionClient(ros.node, MoveGripper, "/sim/gripper/move")
    assert ros.spin_until(gripper.server_is_ready, 60.0), proc.log()
    refused = ros.send_goal(gripper, MoveGripper.Goal(width=1.0, speed=0.05), timeout=60.0,
                            resend_after=5.0)
    assert not refused.accepted, "the handshake goal was accepted"
    return proc, gripper


def _send(ros, gripper: ActionClient, feedback: list[float] | None = None, **goal):
    """Send a MoveGripper goal once (a resent one would move the fingers a second time; the
    ``sim`` fixture matched the answer path); the client goal handle (``.accepted`` says if it
    was)."""
    on_feedback = None if feedback is None else (lambda msg: feedback.append(msg.feedback.width))
    return ros.send_goal(gripper, MoveGripper.Goal(**goal), feedback_callback=on_feedback,
                         resend_after=math.inf)


def _result(ros, handle, timeout: float = 30.0):
    """Wait for the goal's end: the response with ``.status`` and ``.result``."""
    future = handle.get_result_async()
    assert ros.spin_until(future.done, timeout), "no result"
    return future.result()


def test_gripper_moves_at_the_commanded_speed(sim, ros) -> None:
    _, gripper = sim
    closed = _result(ros, _send(ros, gripper, width=0.02, speed=0.1))
    assert closed.status == GoalStatus.STATUS_SUCCEEDED, closed.result.message
    assert closed.result.success and abs(closed.result.width - 0.02) <= 0.005

    feedback: list[float] = []
    speed = 0.04
    opened = _result(ros, _send(ros, gripper, feedback, width=0.08, speed=speed, tolerance=0.001))
    assert opened.status == GoalStatus.STATUS_SUCCEEDED, opened.result.message
    assert opened.result.success and abs(opened.result.width - 0.08) <= 0.001
    # One feedback per physics tick: their count is the motion's duration in sim time.
    duration = len(feedback) / TICK_RATE
    expected = (0.08 - closed.result.width) / speed
    assert abs(duration - expected) <= 0.15 * expected, (duration, expected)
    assert np.all(np.diff(feedback) > -1e-4), "the fingers open steadily"
    half = feedback[len(feedback) // 2]
    assert abs(half - (closed.result.width + 0.08) / 2) < 0.01, "a ramp, not a jump"


def test_grasp_on_nothing_aborts(sim, ros) -> None:
    _, gripper = sim
    response = _result(ros, _send(ros, gripper, width=0.03, speed=0.1, force=20.0,
                                  tolerance=0.005))
    assert response.status == GoalStatus.STATUS_ABORTED
    assert not response.result.success and "nothing grasped" in response.result.message
    assert response.result.width < 0.03 - 0.005, "the fingers closed past the expected object"


def test_gripper_cancel_mid_move(sim, ros) -> None:
    _, gripper = sim
    feedback: list[float] = []
    handle = _send(ros, gripper, feedback, width=0.0, speed=0.01)  # 8 s to close
    assert handle.accepted
    assert ros.spin_until(lambda: feedback and feedback[-1] < 0.07, 30.0), feedback[-3:]
    cancel = handle.cancel_goal_async()
    assert ros.spin_until(cancel.done, 30.0)
    assert len(cancel.result().goals_canceling) == 1
    response = _result(ros, handle)
    assert response.status == GoalStatus.STATUS_CANCELED
    assert not response.result.success
    assert 0.01 < response.result.width < 0.07, "stopped where it was, mid-way"


def test_gripper_rejects_invalid_goals(sim, ros) -> None:
    proc, gripper = sim
    for goal in ({"width": 0.09, "speed": 0.05}, {"width": -0.01, "speed": 0.05},
                 {"width": 0.04, "speed": 0.0}, {"width": 0.04, "speed": -0.1}):
        assert not _send(ros, gripper, **goal).accepted, goal
    assert _send(ros, gripper, width=0.04, speed=0.05).accepted, "valid goals are still served"
    # (the fixture's handshake goal logged a width of 1.0: these are the test's own goals)
    assert "rejected gripper goal: width must be in [0, 0.08] m, got 0.09" in proc.log()
    assert "rejected gripper goal: speed must be in (0," in proc.log()


def test_object_poses_are_the_reset_scene(sim, ros) -> None:
    proc, _ = sim
    truths: list[PoseArray] = []
    ros.node.create_subscription(PoseArray, "/sim/object_poses", truths.append, 10)
    client = ros.node.create_client(ResetScene, "/sim/reset_scene")
    assert ros.spin_until(client.service_is_ready, 30.0)
    response = ros.call(client, ResetScene.Request(object_set="known", num_objects=3, seed=7),
                        timeout=60.0)
    assert response.success, response.message
    # The bridge started with 2 objects: a 3-pose message shows the reset scene.
    assert ros.spin_until(lambda: any(len(t.poses) == 3 for t in truths), 30.0), proc.log()
    truth = next(t for t in truths if len(t.poses) == 3)
    assert truth.header.frame_id == "panda_link0"
    for obj, pose in zip(response.objects, truth.poses, strict=True):
        p, q = obj.pose.position, obj.pose.orientation
        np.testing.assert_allclose([pose.position.x, pose.position.y, pose.position.z],
                                   [p.x, p.y, p.z], atol=1e-3)
        o = pose.orientation
        assert abs(np.dot([o.x, o.y, o.z, o.w], [q.x, q.y, q.z, q.w])) > 1 - 1e-5


def test_domain_parameter_picks_the_cell_and_refuses_unknown_names(launch, ros) -> None:
    bad = launch("sim_bridge", "--ros-args", "-p", "domain:=lab")
    assert bad.wait(60.0) == EXIT_BAD_PARAMETER, bad.log()
    assert "parameter 'domain' = 'lab' refused; allowed: " in bad.log(), bad.log()
    proc = launch("sim_bridge", "--ros-args", "-p", "domain:=shifted", "-p", "num_objects:=2")
    clouds: list[PointCloud2] = []
    ros.node.create_subscription(PointCloud2, "/points2", clouds.append, qos_profile_sensor_data)
    assert ros.spin_until(lambda: clouds, 60.0), proc.log()
    assert "sim_bridge up: shifted cell" in proc.log(), proc.log()
