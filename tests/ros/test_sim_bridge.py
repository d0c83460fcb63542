"""The sim bridge node as a real ROS client sees it: Azure Kinect and franka_ros2 topics."""

from __future__ import annotations

import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, JointState, PointCloud2
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from sqpd_core import pointcloud2 as pc2
from sqpd_interfaces.srv import ResetScene
from sqpd_ros.conversions import cloud_buffer

pytestmark = [pytest.mark.ros, pytest.mark.sim]

ARM = [f"panda_joint{i}" for i in range(1, 8)]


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
    proc, _, _, states = bridge
    assert states[-1].name == ARM + ["panda_finger_joint1", "panda_finger_joint2"]
    start = len(states)
    t0 = time.monotonic()
    ros.spin_until(lambda: False, 2.0)
    rate = (len(states) - start) / (time.monotonic() - t0)
    assert rate >= 30.0, f"/joint_states at {rate:.1f} Hz"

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
    ros.spin_until(lambda: False, 1.5)
    assert _at_goal()
    assert "rejected joint trajectory" in proc.log()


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
