"""sim_bridge node: the simulated cell behind the real drivers' topics.

See docs/ARCHITECTURE.md, "Node graph" and "Hardware contract".

Publishes what franka_ros2 + azure_kinect_ros_driver publish and subscribes what they subscribe:
``/points2`` (organized xyz PointCloud2 in ``depth_camera_link``, NaN for invalid pixels) and
``/depth/camera_info`` (RELIABLE, depth 1, same stamp), ``/joint_states`` (7 arm + 2 finger
joints), ``/<arm_id>_arm_controller/joint_trajectory``. Simulation-only extras: the service
``/sim/reset_scene``, the gripper action ``/sim/gripper/move`` and the ground truth
``/sim/object_poses`` (evaluation only; planners never read it).

The physics is stepped by a timer, a fixed number of steps per tick: never a free-running thread.
All world access holds one lock, since the gripper action waits in another executor thread.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from geometry_msgs.msg import PoseArray
from rclpy.action import ActionServer
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, JointState, PointCloud2
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory

from sim_bridge.cell.config import CameraConfig, CellConfig
from sim_bridge.cell.robot_config import RobotConfig
from sim_bridge.cell.trajectory import InvalidTrajectory
from sim_bridge.cell.world import SimWorld
from sqpd_core import pointcloud2 as pc2
from sqpd_core.geometry import pose_to_pos_quat
from sqpd_interfaces.action import MoveGripper
from sqpd_interfaces.srv import ResetScene
from sqpd_ros.conversions import cloud_msg, pose_msg, superquadric_msg
from sqpd_ros.runner import declare, run_node

CAMERA_FRAME = "depth_camera_link"
SENSOR_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)  # like the K4A driver


class SimBridge(Node):
    """Owns one :class:`SimWorld`; converts its state to messages and commands to calls."""

    def __init__(self) -> None:
        super().__init__("sim_bridge")
        arm_id = declare(self, "arm_id", "panda", "arm prefix: panda or fr3 (joint names, topics)")
        self._object_set = declare(self, "object_set", "known", "initial scene: known | unknown")
        num_objects = int(declare(self, "num_objects", 2, "objects in the initial scene"))
        seed = int(declare(self, "seed", 0, "seed of the initial scene"))
        tick_rate = float(declare(self, "tick_rate", 60.0, "physics ticks per second [Hz]"))
        camera_rate = float(declare(self, "camera_rate", 5.0, "/points2 rate [Hz]"))
        self._noise = bool(declare(self, "point_noise", True, "add the appendix C.1 point noise"))

        cell = CellConfig(robot=RobotConfig(arm_id=arm_id))
        self._world = SimWorld(cell, CameraConfig())
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(seed)
        self._steps_per_tick = max(1, round(1.0 / (tick_rate * cell.time_step)))
        self._ticks_per_frame = max(1, round(tick_rate / camera_rate))
        self._tick = 0
        if not self._world.random_drop(self._object_set, num_objects, np.random.default_rng(seed)):
            raise RuntimeError(f"no acceptable scene of {num_objects} objects for seed {seed}")

        physics = MutuallyExclusiveCallbackGroup()
        self._joint_pub = self.create_publisher(JointState, "/joint_states", 10)
        self._cloud_pub = self.create_publisher(PointCloud2, "/points2", SENSOR_QOS)
        self._info_pub = self.create_publisher(CameraInfo, "/depth/camera_info", SENSOR_QOS)
        self._truth_pub = self.create_publisher(PoseArray, "/sim/object_poses", 10)
        self.create_subscription(JointTrajectory, f"/{arm_id}_arm_controller/joint_trajectory",
                                 self._on_trajectory, 10, callback_group=physics)
        self.create_service(ResetScene, "/sim/reset_scene", self._on_reset, callback_group=physics)
        self._gripper = ActionServer(self, MoveGripper, "/sim/gripper/move", self._on_gripper,
                                     callback_group=ReentrantCallbackGroup())
        self.create_timer(1.0 / tick_rate, self._on_tick, callback_group=physics)
        self.get_logger().info(
            f"sim_bridge up: {num_objects} {self._object_set} objects (seed {seed}), "
            f"{self._steps_per_tick} physics steps per {1e3 / tick_rate:.1f} ms tick")

    # ---------------------------------------------------------------- callbacks
    def _on_tick(self) -> None:
        with self._lock:
            self._world.step(self._steps_per_tick)
            robot = self._world.robot
            header = Header(stamp=self.get_clock().now().to_msg())
            self._joint_pub.publish(JointState(
                header=header, name=list(robot.joint_names),
                position=robot.joint_positions().tolist(),
                velocity=robot.joint_velocities().tolist()))
            self._tick += 1
            if self._tick % self._ticks_per_frame == 0:
                self._publish_camera(header)

    def _publish_camera(self, header: Header) -> None:
        frame = self._world.render_camera(self._world.wrist_camera_pose(),
                                          self._rng if self._noise else None)
        cam_header = Header(stamp=header.stamp, frame_id=CAMERA_FRAME)
        self._cloud_pub.publish(cloud_msg(pc2.xyz_to_buffer(frame.points), cam_header))
        self._info_pub.publish(camera_info(self._world.camera, cam_header))
        truth = PoseArray(header=Header(stamp=header.stamp, frame_id=self._base_frame))
        positions, quats = pose_to_pos_quat(self._world.object_poses())
        truth.poses = [pose_msg(p, q) for p, q in zip(positions, quats, strict=True)]
        self._truth_pub.publish(truth)

    @property
    def _base_frame(self) -> str:
        return self._world.config.robot.base_link

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        points = msg.points
        times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in points]
        positions = [list(p.positions) for p in points]
        has_velocity = [len(p.velocities) > 0 for p in points]
        try:
            if any(has_velocity) and not all(has_velocity):
                raise InvalidTrajectory("velocities must be given for every point or for none")
            if not points:
                raise InvalidTrajectory("empty trajectory received")
            velocities = [list(p.velocities) for p in points] if all(has_velocity) else None
            with self._lock:
                self._world.robot.set_trajectory(list(msg.joint_names), times, positions,
                                                 velocities)
        except InvalidTrajectory as err:
            self.get_logger().warn(f"rejected joint trajectory: {err}")

    def _on_reset(self, request: ResetScene.Request, response: ResetScene.Response):
        try:
            with self._lock:
                ok = self._world.random_drop(request.object_set, int(request.num_objects),
                                             np.random.default_rng(request.seed))
                specs, poses = self._world.object_specs, self._world.object_poses()
        except ValueError as err:
            response.success, response.message = False, str(err)
            return response
        response.success = ok
        response.message = "" if ok else "no acceptable scene for this seed; world is empty"
        positions, quats = pose_to_pos_quat(poses)
        response.objects = [superquadric_msg(i, positions[i], quats[i], spec.half_extents,
                                             *spec.exponents) for i, spec in enumerate(specs)]
        return response

    def _on_gripper(self, goal_handle):
        goal = goal_handle.request
        tolerance = goal.tolerance or 0.005
        with self._lock:
            self._world.robot.set_gripper(float(goal.width))
        result = MoveGripper.Result()
        deadline = time.monotonic() + 5.0
        width = self._gripper_width()
        while time.monotonic() < deadline:
            time.sleep(0.05)
            previous, width = width, self._gripper_width()
            goal_handle.publish_feedback(MoveGripper.Feedback(width=width))
            if abs(width - goal.width) <= tolerance or (goal.force > 0
                                                        and abs(width - previous) < 1e-5):
                break  # reached, or (grasp) blocked by an object
        result.width = width
        result.success = abs(width - goal.width) <= tolerance
        result.message = "" if result.success else f"stopped at width {width:.4f} m"
        goal_handle.succeed()
        return result

    def _gripper_width(self) -> float:
        with self._lock:
            return self._world.robot.gripper_width()


def camera_info(camera: CameraConfig, header: Header) -> CameraInfo:
    """CameraInfo matching the rendered images: pinhole K, no distortion, P = [K | 0]."""
    K = camera.intrinsics
    P = np.zeros((3, 4))
    P[:, :3] = K
    return CameraInfo(header=header, height=camera.height, width=camera.width,
                      distortion_model="rational_polynomial", d=[0.0] * 8,
                      k=K.reshape(-1).tolist(), r=np.eye(3).reshape(-1).tolist(),
                      p=P.reshape(-1).tolist())


def main(args: list[str] | None = None) -> None:
    run_node(SimBridge, args, executor_factory=MultiThreadedExecutor)


if __name__ == "__main__":
    main()
