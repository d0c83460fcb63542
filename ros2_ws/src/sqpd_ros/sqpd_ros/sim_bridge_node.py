"""sim_bridge node: the simulated cell behind the real drivers' topics.

See docs/ARCHITECTURE.md, "Node graph" and "Hardware contract".

Publishes what franka_ros2 + azure_kinect_ros_driver publish and subscribes what they subscribe:
``/points2`` (organized xyz PointCloud2 in ``depth_camera_link``, NaN for invalid pixels) and
``/depth/camera_info`` (RELIABLE, depth 1, same stamp), ``/joint_states`` (7 arm + 2 finger
joints), ``/<arm_id>_arm_controller/joint_trajectory``. Simulation-only extras: the service
``/sim/reset_scene``, the gripper action ``/sim/gripper/move`` (franka_gripper's move and grasp,
see sqpd_ros.sim_gripper) and the ground truth ``/sim/object_poses`` (evaluation only; planners
never read it).

The physics is stepped by a timer, a fixed number of steps per tick: never a free-running thread.
Everything runs on one single-threaded executor, so no callback races another: a gripper goal's
execute callback is a coroutine that waits (without a thread) until the physics timer ends it.

Time: the bridge is the cell's clock. Every tick it publishes its simulated time (steps x time
step since the world was created; a scene reset steps the settling, so it only moves forward) on
``/clock`` (rosgraph_msgs/Clock), before the tick's other messages. The tick timer runs on the
steady (wall) clock, ``real_time_factor`` simulated seconds per wall second (1 = real time, the
default; 0 = as fast as the CPU allows; a late timer call catches up at most ``MAX_CATCH_UP``
ticks, a longer lag is dropped), never on the ROS clock, which with ``use_sim_time``
would wait for the bridge's own /clock. With ``use_sim_time: true`` (rclpy's built-in parameter,
which every node of the graph then gets) every stamp the bridge publishes is that simulated time,
exactly the /clock value of its tick; with the default ``false`` the stamps are the node clock's
(system time), as the real drivers stamp.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from geometry_msgs.msg import PoseArray
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import CameraInfo, JointState, PointCloud2
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory

from sim_bridge.cell.config import CameraConfig
from sim_bridge.cell.domains import DOMAINS, domain
from sim_bridge.cell.robot_config import MAX_GRIPPER_WIDTH, RobotConfig
from sim_bridge.cell.trajectory import InvalidTrajectory
from sim_bridge.cell.world import SimWorld
from sqpd_core import pointcloud2 as pc2
from sqpd_core.data.objects import OBJECT_SETS, object_library
from sqpd_core.geometry import pose_from_pos_quat, pose_to_pos_quat
from sqpd_interfaces.action import MoveGripper
from sqpd_interfaces.srv import ResetScene
from sqpd_ros.conversions import cloud_msg, pose_msg, superquadric_msg
from sqpd_ros.runner import ParameterError, declare, run_node
from sqpd_ros.sim_gripper import GripperMotion, Outcome, goal_error

CAMERA_FRAME = "depth_camera_link"
SENSOR_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)  # like the K4A driver
#: Most ticks one late timer call catches up (see _Pace).
MAX_CATCH_UP = 30
#: What the hand_to_camera parameter must be.
MOUNT_CONSTRAINTS = "7 finite numbers x y z qx qy qz qw with a unit quaternion (norm 1 +- 1e-3)"


@dataclass
class _GripperGoal:
    """The running gripper goal: its handle, its motion, and the future its coroutine awaits."""

    handle: ServerGoalHandle
    motion: GripperMotion
    done: Future


class SimBridge(Node):
    """Owns one :class:`SimWorld`; converts its state to messages and commands to calls."""

    def __init__(self) -> None:
        super().__init__("sim_bridge")
        param = partial(declare, self)
        arm_id = param("arm_id", RobotConfig.arm_id,
                       "arm prefix of joint names, frames and topics (the simulated URDF, "
                       "pybullet_data's franka_panda, has panda_* joints)",
                       choices=(RobotConfig.arm_id,))
        self._object_set = param("object_set", "known", "object library of the initial scene",
                                 choices=OBJECT_SETS)
        max_objects = min(len(object_library(name)) for name in OBJECT_SETS)
        num_objects = param("num_objects", 2, "objects in the initial scene",
                            bounds=(1, max_objects))
        seed = param("seed", 0, "seed of the initial scene", bounds=(0, 2**31 - 1))
        profile = domain(param("domain", "train", "cell profile (sim_bridge.cell.domains): "
                               "physics and camera of the simulated cell; train = the cell the "
                               "shipped models were trained on, shifted = the held-out other "
                               "cell", choices=tuple(DOMAINS)))
        cell = replace(profile.cell, robot=RobotConfig(arm_id=arm_id))
        physics_rate = 1.0 / cell.time_step
        divides = f"a rate that divides the {physics_rate:g} Hz physics rate"
        tick_rate = param("tick_rate", 60.0, f"physics ticks per second; each tick steps the "
                          f"physics {physics_rate:g}/tick_rate times and publishes /joint_states "
                          "[Hz]", bounds=(1.0, physics_rate), constraints=divides)
        steps = physics_rate / tick_rate
        if abs(steps - round(steps)) > 1e-6:
            raise ParameterError(self, "tick_rate", tick_rate, divides)
        camera_rate = param("camera_rate", 5.0, "/points2, /depth/camera_info and "
                            "/sim/object_poses rate [Hz]", bounds=(0.1, 30.0),
                            constraints="at most tick_rate")
        if camera_rate > tick_rate:
            raise ParameterError(self, "camera_rate", camera_rate,
                                 f"at most tick_rate ({tick_rate} Hz)")
        real_time_factor = param("real_time_factor", 1.0, "simulated seconds per wall second the "
                                 "tick timer aims at (a steady-clock timer); 0 = as fast as the "
                                 "CPU allows [-]", bounds=(0.0, 100.0))
        self._noise = param("point_noise", True, "add the 1 mm point noise of appendix C.1 to "
                            "/points2")
        mount = param("hand_to_camera", _pose7(profile.camera.hand_to_camera_matrix),
                      "pose of depth_camera_link in the hand frame: x y z [m] qx qy qz qw; "
                      "the hand-eye calibration on the real cell", constraints=MOUNT_CONSTRAINTS)

        self._world = SimWorld(cell, replace(profile.camera,
                                             hand_to_camera=_mount_matrix(self, mount)))
        self._rng = np.random.default_rng(seed)
        self._steps_per_tick = round(steps)
        self._ticks_per_frame = max(1, round(tick_rate / camera_rate))
        self._tick = 0
        self._gripper_goal: _GripperGoal | None = None
        if not self._world.random_drop(self._object_set, num_objects, np.random.default_rng(seed)):
            raise ParameterError(self, "num_objects", num_objects, f"a number of "
                                 f"{self._object_set} objects for which seed {seed} gives an "
                                 "acceptable scene (random_drop found none)")

        self._sim_stamps = bool(self.get_parameter("use_sim_time").value)
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
        self._joint_pub = self.create_publisher(JointState, "/joint_states", 10)
        self._cloud_pub = self.create_publisher(PointCloud2, "/points2", SENSOR_QOS)
        self._info_pub = self.create_publisher(CameraInfo, "/depth/camera_info", SENSOR_QOS)
        self._truth_pub = self.create_publisher(PoseArray, "/sim/object_poses", 10)
        self.create_subscription(JointTrajectory, f"/{arm_id}_arm_controller/joint_trajectory",
                                 self._on_trajectory, 10)
        self.create_service(ResetScene, "/sim/reset_scene", self._on_reset)
        self._gripper = ActionServer(self, MoveGripper, "/sim/gripper/move", self._on_gripper,
                                     goal_callback=self._on_gripper_goal,
                                     cancel_callback=lambda _: CancelResponse.ACCEPT)
        period = 0.0 if real_time_factor == 0.0 else 1.0 / (tick_rate * real_time_factor)
        self._pace = _Pace(period)
        self.create_timer(period, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        pace = ("as fast as the CPU allows" if real_time_factor == 0.0
                else f"every {1e3 * period:.1f} ms of wall time")
        self.get_logger().info(
            f"sim_bridge up: {profile.name} cell, {num_objects} {self._object_set} objects "
            f"(seed {seed}), "
            f"{self._steps_per_tick} physics steps per tick of {1e3 / tick_rate:.1f} ms sim time, "
            f"{pace}; stamps from {'sim time' if self._sim_stamps else 'the system clock'}")

    def destroy_node(self) -> None:
        """Abort a running gripper goal (its client sees ABORTED), then destroy the node."""
        if self._gripper_goal is not None:
            self._gripper_goal.handle.abort()
        self._gripper.destroy()
        super().destroy_node()

    # ---------------------------------------------------------------- callbacks
    def _on_timer(self) -> None:
        for _ in range(self._pace.due(time.monotonic())):
            self._on_tick()

    def _on_tick(self) -> None:
        goal = self._gripper_goal
        robot = self._world.robot
        for _ in range(self._steps_per_tick):
            if goal is not None:
                robot.set_gripper(goal.motion.command(self._world.config.time_step),
                                  grasp=goal.motion.grasp)
            self._world.step()
        if goal is not None:
            self._follow_gripper(goal)
        sim_now = Time(nanoseconds=round(self._world.sim_time * 1e9)).to_msg()
        self._clock_pub.publish(ClockMsg(clock=sim_now))
        header = Header(stamp=sim_now if self._sim_stamps else self.get_clock().now().to_msg())
        self._joint_pub.publish(JointState(
            header=header, name=list(robot.joint_names),
            position=robot.joint_positions().tolist(),
            velocity=robot.joint_velocities().tolist()))
        self._tick += 1
        if self._tick % self._ticks_per_frame == 0:
            self._publish_camera(header)

    def _follow_gripper(self, goal: _GripperGoal) -> None:
        """One tick of the running gripper goal: feedback, then cancel or judge it."""
        width = self._world.robot.gripper_width()
        goal.handle.publish_feedback(MoveGripper.Feedback(width=width))
        if goal.handle.is_cancel_requested:
            goal.motion.stop(Outcome.CANCELED, width, f"canceled at {width:.4f} m")
        else:
            goal.motion.update(self._world.sim_time, width)
        if goal.motion.outcome is not None:
            self._end_gripper_goal(goal)

    def _end_gripper_goal(self, goal: _GripperGoal) -> None:
        self._world.robot.set_gripper(goal.motion.hold_width, grasp=goal.motion.grasp)
        self._gripper_goal = None
        goal.done.set_result(goal.motion.outcome)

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
            self._world.robot.set_trajectory(list(msg.joint_names), times, positions,
                                             velocities)
        except InvalidTrajectory as err:
            self.get_logger().warn(f"rejected joint trajectory: {err}")

    def _on_reset(self, request: ResetScene.Request, response: ResetScene.Response):
        try:
            ok = self._world.random_drop(request.object_set, int(request.num_objects),
                                         np.random.default_rng(request.seed))
        except ValueError as err:
            response.success, response.message = False, str(err)
            return response
        specs, poses = self._world.object_specs, self._world.object_poses()
        response.success = ok
        response.message = "" if ok else "no acceptable scene for this seed; world is empty"
        positions, quats = pose_to_pos_quat(poses)
        response.objects = [superquadric_msg(i, positions[i], quats[i], spec.half_extents,
                                             *spec.exponents) for i, spec in enumerate(specs)]
        return response

    def _on_gripper_goal(self, goal: MoveGripper.Goal) -> GoalResponse:
        """Refuse a goal franka_gripper would refuse (width outside the hand, speed <= 0)."""
        error = goal_error(goal.width, goal.speed, goal.force, goal.tolerance,
                           MAX_GRIPPER_WIDTH, 2.0 * self._world.config.robot.gripper_max_speed)
        if error:
            self.get_logger().warn(f"rejected gripper goal: {error}")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    async def _on_gripper(self, goal_handle: ServerGoalHandle) -> MoveGripper.Result:
        """Run one move/grasp; a newer goal preempts (aborts) the running one."""
        width = self._world.robot.gripper_width()
        if self._gripper_goal is not None:
            self._gripper_goal.motion.stop(Outcome.ABORTED, width, "preempted by a newer goal")
            self._end_gripper_goal(self._gripper_goal)
        request = goal_handle.request
        motion = GripperMotion(request.width, request.speed, request.tolerance,
                               grasp=request.force > 0.0, start_width=width,
                               start_time=self._world.sim_time, max_width=MAX_GRIPPER_WIDTH)
        goal = _GripperGoal(goal_handle, motion, Future())
        self._gripper_goal = goal
        # Ends at the latest at the motion's sim-time deadline (GripperMotion.update).
        outcome = await goal.done
        {Outcome.SUCCEEDED: goal_handle.succeed, Outcome.ABORTED: goal_handle.abort,
         Outcome.CANCELED: goal_handle.canceled}[outcome]()
        return MoveGripper.Result(success=outcome is Outcome.SUCCEEDED, message=motion.message,
                                  width=motion.final_width)


class _Pace:
    """How many ticks a timer call runs so that ticks keep to one per ``period`` of wall time.

    A call that comes late (a slow render, a loaded machine) runs the ticks that are due, at
    most :data:`MAX_CATCH_UP`; a longer delay is dropped (the pace restarts), never run as a
    burst. Period 0 (as fast as the CPU allows): one tick per call.
    """

    def __init__(self, period: float) -> None:
        self._period = period
        self._start: float | None = None  # wall time [s] the pace counts from
        self._ticks = 0  # ticks run since then

    def due(self, now: float) -> int:
        """Ticks to run at wall time ``now`` [s, steady clock]."""
        if self._period == 0.0:
            return 1
        if self._start is None:
            self._start = now
        due = int((now - self._start) / self._period) + 1 - self._ticks
        if due > MAX_CATCH_UP:
            self._start, self._ticks, due = now, 0, 1
        self._ticks += max(due, 0)
        return max(due, 0)


def _pose7(T: np.ndarray) -> list[float]:
    """A (4, 4) pose as the 7 numbers x y z qx qy qz qw of a parameter."""
    position, quaternion = pose_to_pos_quat(T)
    return [float(v) for v in (*position, *quaternion)]


def _mount_matrix(node: Node, mount: list[float]) -> np.ndarray:
    """The (4, 4) pose of the hand_to_camera parameter; ParameterError if it is not one."""
    values = np.asarray(mount, dtype=np.float64)
    if (values.shape != (7,) or not np.all(np.isfinite(values))
            or abs(np.linalg.norm(values[3:]) - 1.0) > 1e-3):
        raise ParameterError(node, "hand_to_camera", list(mount), MOUNT_CONSTRAINTS)
    return pose_from_pos_quat(values[:3], values[3:])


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
    run_node(SimBridge, args)


if __name__ == "__main__":
    main()
