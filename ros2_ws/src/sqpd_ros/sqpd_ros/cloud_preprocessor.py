"""cloud_preprocessor: /points2 + /joint_states -> /sqpd/scene_cloud, object points in base frame.

Thin adapter: PointCloud2 -> (H, W, 3) camera points -> :func:`sqpd_core.perception.pipeline.
preprocess_scene` with the camera pose -> PointCloud2 (x, y, z float32, frame ``<arm_id>_link0``,
the input cloud's stamp): exactly ``num_points`` points, or none (width 0) when the workspace
holds no objects.

Camera pose: a wrist camera (``camera_mount: wrist``) is at FK(hand) * ``hand_to_camera``, with
the joints of the buffered /joint_states message whose stamp is nearest the cloud's; a static
camera (``camera_mount: static``) at ``base_to_camera``. A cloud waits (at most
``joint_state_wait`` seconds) for a joint state stamped at or after it, so the nearest one is in
the buffer; it is processed on the first of those events or on the wait timer.

Latest wins: /points2 is read with depth 1 (sensor-data QoS, best effort), and at most one
cloud waits here; a newer cloud replaces it. Memory is bounded by that slot and the joint-state
buffer.

A cloud or joint state the node cannot use is refused with a logged reason, one line per kind of
reason per ``refusal_log_period`` (several kinds share no throttle, unlike rclpy's per-call-site
``throttle_duration_sec``), and nothing is published for it; the node keeps running.
"""

from __future__ import annotations

import time
from collections import deque
from functools import partial

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Header

from sqpd_core import pointcloud2 as pc2
from sqpd_core.cell import DEFAULT_HAND_TO_CAMERA, CellGeometry
from sqpd_core.geometry import pose_from_pos_quat, pose_to_pos_quat
from sqpd_core.kinematics import ARM_IDS, arm_model
from sqpd_core.perception.pipeline import PipelineConfig, preprocess_scene
from sqpd_ros.conversions import XYZ_FIELDS, InputError, checked_cloud_buffer, cloud_msg
from sqpd_ros.refusal_log import RefusalLog
from sqpd_ros.runner import ParameterError, declare, run_node

#: /points2 as sensor data: best effort, only the newest cloud kept (latest wins).
CLOUD_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
#: /sqpd/scene_cloud: like the camera driver publishes /points2.
SCENE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
POSE_CONSTRAINTS = "7 finite numbers x y z qx qy qz qw with a unit quaternion (norm 1 +- 1e-3)"
#: How often a waiting cloud is looked at [s].
_WAIT_POLL_S = 0.02
#: Range of the table_z parameter [m] (as dynamics_server's).
TABLE_Z_BOUNDS = (-1.0, 1.5)


def decode_cloud(msg: PointCloud2, max_points: int) -> np.ndarray:
    """The camera points of a /points2 message, validated.

    Returns:
        (H, W, 3) float32 [m] in the message's frame, NaN for no return; at least one finite.

    Raises:
        InputError: no points, more than ``max_points``, a layout that does not add up
            (point_step/row_step/offsets/data length), x/y/z missing or not FLOAT32 count 1, or
            no finite point.
    """
    count = msg.height * msg.width
    if count == 0:
        raise InputError("empty", f"empty cloud ({msg.height} x {msg.width})")
    xyz = pc2.buffer_to_xyz(checked_cloud_buffer(msg, max_points, XYZ_FIELDS))
    if not np.isfinite(xyz).all(axis=-1).any():
        raise InputError("invalid", f"cloud of {count} points has no finite point")
    return xyz


def _nanoseconds(header: Header) -> int:
    return header.stamp.sec * 10**9 + header.stamp.nanosec


class CloudPreprocessor(Node):
    """Turns each camera frame into the object points of the scene, in the base frame."""

    def __init__(self) -> None:
        super().__init__("cloud_preprocessor")
        param = partial(declare, self)
        arm_id = param("arm_id", "panda", "Franka arm: joint names <arm_id>_joint1..7, output "
                       "frame <arm_id>_link0", choices=ARM_IDS)
        mount = param("camera_mount", "wrist", "wrist: camera pose = FK(hand) * hand_to_camera "
                      "at the joint state nearest each cloud; static: base_to_camera",
                      choices=("wrist", "static"))
        hand_to_camera = param("hand_to_camera", _pose7(np.asarray(DEFAULT_HAND_TO_CAMERA)),
                               "pose of the camera frame in the hand frame: x y z [m] qx qy qz qw "
                               "(camera_mount wrist; the hand-eye calibration, as sim_bridge's)",
                               constraints=POSE_CONSTRAINTS)
        base_to_camera = param("base_to_camera", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
                               "pose of the camera frame in the base frame: x y z [m] qx qy qz "
                               "qw (camera_mount static only)", constraints=POSE_CONSTRAINTS)
        self._camera_frame = param("camera_frame", "depth_camera_link", "frame_id every "
                                   "/points2 cloud must carry", constraints="a non-empty name")
        table_z = param("table_z", CellGeometry.table_z, "table top height in the base frame, "
                        "the prior of the table fit [m]; measure it on the real cell",
                        bounds=TABLE_Z_BOUNDS)
        num_points = param("num_points", 2048, "points of each scene cloud", bounds=(1, 65536))
        seed = param("seed", 0, "seed of the RANSAC and resampling draws",
                     bounds=(0, 2**31 - 1))
        self._max_points = param("max_points", 2_000_000, "largest /points2 cloud accepted "
                                 "(height x width)", bounds=(1, 100_000_000))
        buffer_size = param("joint_state_buffer", 120, "joint states kept to match clouds to "
                            "(120 = 2 s of the 60 Hz /joint_states)", bounds=(1, 100_000))
        self._max_age_ns = round(1e9 * param(
            "max_joint_state_age", 0.05, "largest |stamp difference| between a cloud and the "
            "joint state it is posed with [s]", bounds=(0.0, 10.0)))
        self._wait_s = param("joint_state_wait", 0.2, "longest a cloud waits for a joint state "
                             "stamped at or after it [s]", bounds=(0.0, 10.0))
        log_period = param("refusal_log_period", 5.0, "a refusal reason is logged at most "
                           "once per this period, per kind of reason [s]", bounds=(0.0, 3600.0))
        if not self._camera_frame:
            raise ParameterError(self, "camera_frame", "", "a non-empty name")
        self._hand_to_camera = _pose_matrix(self, "hand_to_camera", hand_to_camera)
        static = _pose_matrix(self, "base_to_camera", base_to_camera)
        self._base_to_camera = static if mount == "static" else None
        self._arm = arm_model(arm_id)
        self._config = PipelineConfig(geometry=CellGeometry(table_z=table_z),
                                      num_points=num_points)
        self._rng = np.random.default_rng(seed)
        # (stamp [ns], (7,) arm joints [rad]) of the last joint states, oldest first
        self._states: deque[tuple[int, np.ndarray]] = deque(maxlen=buffer_size)
        self._pending: tuple[PointCloud2, float] | None = None  # the cloud, its arrival [s]
        self._refusals = RefusalLog(self.get_logger(), log_period)
        self._pub = self.create_publisher(PointCloud2, "/sqpd/scene_cloud", SCENE_QOS)
        self.create_subscription(PointCloud2, "/points2", self._on_cloud, CLOUD_QOS)
        if self._base_to_camera is None:
            self.create_subscription(JointState, "/joint_states", self._on_joint_state, 10)
            self.create_timer(_WAIT_POLL_S, self._process_pending)
        self.get_logger().info(
            f"publishing /sqpd/scene_cloud ({num_points} points in {self._arm.base_frame}) from "
            f"/points2, {mount} camera")

    # ---------------------------------------------------------------- callbacks
    def _on_cloud(self, msg: PointCloud2) -> None:
        if self._base_to_camera is not None:
            self._process(msg, self._base_to_camera)
            return
        self._pending = (msg, time.monotonic())  # a waiting older cloud is dropped
        self._process_pending()

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            q = self._arm_joints(msg)
        except InputError as err:
            self._refusals.log(err.kind, f"ignored /joint_states message: {err}")
            return
        self._states.append((_nanoseconds(msg.header), q))
        self._process_pending()

    def _process_pending(self) -> None:
        """Process the waiting cloud once a joint state at or after its stamp is here, or once
        it has waited ``joint_state_wait``."""
        if self._pending is None:
            return
        msg, arrival = self._pending
        stamp = _nanoseconds(msg.header)
        newest = self._states[-1][0] if self._states else None
        if (newest is None or newest < stamp) and time.monotonic() - arrival < self._wait_s:
            return
        self._pending = None
        try:
            camera = self._wrist_camera_pose(stamp)
        except InputError as err:
            self._refuse(err)
            return
        self._process(msg, camera)

    # ---------------------------------------------------------------- work
    def _arm_joints(self, msg: JointState) -> np.ndarray:
        """(7,) float64 arm joints [rad] of a joint state, in ``<arm_id>_joint1..7`` order."""
        if len(msg.position) != len(msg.name):
            raise InputError("joint_state_joints", f"{len(msg.name)} names but "
                             f"{len(msg.position)} positions")
        positions = dict(zip(msg.name, msg.position, strict=True))
        missing = [name for name in self._arm.joint_names if name not in positions]
        if missing:
            raise InputError("joint_state_joints", f"lacks joints {missing}")
        q = np.array([positions[name] for name in self._arm.joint_names], dtype=np.float64)
        if not np.all(np.isfinite(q)):
            raise InputError("joint_state_joints", f"non-finite arm joints {q.tolist()}")
        return q

    def _wrist_camera_pose(self, stamp: int) -> np.ndarray:
        """(4, 4) camera pose in the base frame [m] at the joint state nearest ``stamp`` [ns]."""
        if not self._states:
            raise InputError("no_joint_state", "no usable /joint_states message received "
                             f"within {self._wait_s:g} s of it")
        state_stamp, q = min(self._states, key=lambda item: abs(item[0] - stamp))
        if abs(state_stamp - stamp) > self._max_age_ns:
            raise InputError("joint_state_age", f"the nearest joint state is "
                             f"{abs(state_stamp - stamp) / 1e9:.3f} s from it (max "
                               f"{self._max_age_ns / 1e9:g} s)")
        return self._arm.hand_pose(q) @ self._hand_to_camera

    def _process(self, msg: PointCloud2, base_to_camera: np.ndarray) -> None:
        try:
            if msg.header.frame_id != self._camera_frame:
                raise InputError("frame", f"cloud in frame {msg.header.frame_id!r}, expected "
                                 f"{self._camera_frame!r}")
            xyz = decode_cloud(msg, self._max_points)
        except InputError as err:
            self._refuse(err)
            return
        scene = preprocess_scene(xyz, base_to_camera, self._config, self._rng)
        if not scene.has_objects:
            self._refusals.log("no_objects", scene.reason, warn=False)
        header = Header(stamp=msg.header.stamp, frame_id=self._arm.base_frame)
        self._pub.publish(cloud_msg(pc2.xyz_to_buffer(scene.points), header))

    def _refuse(self, err: InputError) -> None:
        self._refusals.log(err.kind, f"refused /points2 cloud: {err}")


def _pose7(T: np.ndarray) -> list[float]:
    """A (4, 4) pose as the 7 numbers x y z qx qy qz qw of a parameter."""
    position, quaternion = pose_to_pos_quat(T)
    return [float(v) for v in (*position, *quaternion)]


def _pose_matrix(node: Node, name: str, values: list[float]) -> np.ndarray:
    """The (4, 4) pose of a 7-number pose parameter; ParameterError if it is not one."""
    array = np.asarray(values, dtype=np.float64)
    if (array.shape != (7,) or not np.all(np.isfinite(array))
            or abs(np.linalg.norm(array[3:]) - 1.0) > 1e-3):
        raise ParameterError(node, name, list(values), POSE_CONSTRAINTS)
    return pose_from_pos_quat(array[:3], array[3:])


def main(args: list[str] | None = None) -> None:
    run_node(CloudPreprocessor, args)


if __name__ == "__main__":
    main()
