"""Parameters and constants of the simulated Franka Panda (no pybullet: safe for configs).

Units: SI (m, rad, s, N). Joint vectors are in the order ``{arm_id}_joint1..7``.

Tool tip ("TCP"): the point :data:`TOOL_TIP_OFFSET` = 0.1034 m along the ``panda_hand`` z axis,
orientation equal to the hand's. This is franka_description's ``panda_hand_tcp`` (the centre
of the fingertip pads), so the same number works on the real robot; the URDF's own
``panda_grasptarget`` (0.105 m) is not used. The physical finger ends at about 0.112 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sqpd_core.planning.gripper import GripperModel

__all__ = [
    "MAX_GRIPPER_WIDTH",
    "NUM_ARM_JOINTS",
    "PANDA_HOME_JOINTS",
    "PANDA_MAX_JOINT_VELOCITY",
    "TOOL_TIP_OFFSET",
    "RobotConfig",
]

#: Home joint configuration of the authors' data generation [rad]; it parks the
#: hand behind and above the base, out of a front camera's view.
PANDA_HOME_JOINTS: tuple[float, ...] = (0.1391, -1.5436, 0.1370, -1.9155, 0.0078, 1.1054, 0.9749)
#: Distance of the tool tip (fingertip pad centre) from the ``panda_hand`` origin along hand z [m].
TOOL_TIP_OFFSET: float = GripperModel.tcp_offset  # one owner: the planner's gripper model
#: Maximum gripper opening of the Franka hand [m] (2 x the 0.04 m finger joint limit).
MAX_GRIPPER_WIDTH: float = 0.08
#: Franka Panda joint velocity limits (datasheet = the URDF's) [rad/s].
PANDA_MAX_JOINT_VELOCITY: tuple[float, ...] = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)

#: Arm joints of the Panda (the length of every arm joint vector).
NUM_ARM_JOINTS = 7


@dataclass(frozen=True)
class RobotConfig:
    """Parameters of the simulated Panda. Validated on construction (``ValueError``)."""

    #: Robot prefix: joints ``{arm_id}_joint1..7``, ``{arm_id}_finger_joint1/2``, links
    #: ``{arm_id}_link0`` (base) and ``{arm_id}_hand``. Must match the URDF's names.
    arm_id: str = "panda"
    #: URDF path, absolute or relative to ``pybullet_data.getDataPath()``.
    urdf: str = "franka_panda/panda.urdf"
    #: Base position in the world frame [m]; the cell puts the base at the origin.
    base_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: Base orientation in the world frame, quaternion (x, y, z, w).
    base_orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    #: Joint configuration the robot is created in [rad] (the authors' home pose).
    home_joints: tuple[float, ...] = PANDA_HOME_JOINTS
    #: Gripper opening the robot is created with [m] (open, as after Franka homing).
    home_gripper_width: float = MAX_GRIPPER_WIDTH
    #: PyBullet POSITION_CONTROL position gain (dimensionless, the fraction of the position error
    #: corrected per step; 0.3 at 240 Hz is a ~14 ms time constant with velocity feed-forward).
    position_gain: float = 0.3
    #: PyBullet POSITION_CONTROL velocity gain (dimensionless; 1 = full velocity feed-forward).
    velocity_gain: float = 1.0
    #: Per-joint velocity clamp of the motors [rad/s] (Panda limits).
    max_joint_velocity: tuple[float, ...] = PANDA_MAX_JOINT_VELOCITY
    #: A trajectory is done when every arm joint is this close to its final point [rad].
    tracking_tolerance: float = 0.01
    #: Maximum force of each finger motor [N] (the URDF effort limit).
    gripper_force: float = 20.0
    #: Finger speed limit [m/s] (the URDF velocity limit).
    gripper_max_speed: float = 0.2
    #: Finger contact friction, as in the authors' simulation: lateral, spinning
    #: [m], rolling [m]. Low lateral friction keeps pushes from dragging objects sideways.
    finger_lateral_friction: float = 0.1
    finger_spinning_friction: float = 0.1
    finger_rolling_friction: float = 1e-4
    #: Lateral friction of the fingers while they grasp (franka_gripper ``~/grasp``) [-]: a
    #: grasp holds the object between the fingers' rubber pads, a push touches it with their
    #: outer faces (``finger_lateral_friction``). PyBullet multiplies the two bodies'
    #: coefficients: 1.0 x the objects' 0.4 grips with 0.4, the push value with 0.04, too
    #: little for the 20 N fingers to lift a 0.2 kg box (measured: a 2 x 10 x 13 cm box of
    #: the unknown set stayed on the table, with the pads it rose 10 cm).
    finger_pad_lateral_friction: float = 1.0
    #: Tool tip offset along the hand z axis [m], see :data:`TOOL_TIP_OFFSET`.
    tool_offset: float = TOOL_TIP_OFFSET
    #: IK acceptance: tool-tip position residual [m] and orientation residual [rad].
    ik_position_tolerance: float = 1e-3
    ik_orientation_tolerance: float = 1e-2
    #: Iterations of each PyBullet IK call (null-space solve, then each polishing round).
    ik_max_iterations: int = 200

    def __post_init__(self) -> None:
        if not self.arm_id.isidentifier():
            raise ValueError(f"arm_id must be an identifier, got {self.arm_id!r}")
        _check_vector(self.base_position, 3, "base_position")
        _check_vector(self.base_orientation, 4, "base_orientation")
        if abs(float(np.linalg.norm(self.base_orientation)) - 1.0) > 1e-6:
            raise ValueError(
                f"base_orientation must be a unit quaternion, got {self.base_orientation}"
            )
        _check_vector(self.home_joints, NUM_ARM_JOINTS, "home_joints")
        _check_vector(self.max_joint_velocity, NUM_ARM_JOINTS, "max_joint_velocity")
        if min(self.max_joint_velocity) <= 0.0:
            raise ValueError(f"max_joint_velocity must be > 0, got {self.max_joint_velocity}")
        if not 0.0 <= self.home_gripper_width <= MAX_GRIPPER_WIDTH:
            raise ValueError(
                f"home_gripper_width must be in [0, {MAX_GRIPPER_WIDTH}] m, "
                f"got {self.home_gripper_width}"
            )
        positive = {
            "position_gain": self.position_gain,
            "velocity_gain": self.velocity_gain,
            "tracking_tolerance": self.tracking_tolerance,
            "gripper_force": self.gripper_force,
            "gripper_max_speed": self.gripper_max_speed,
            "tool_offset": self.tool_offset,
            "ik_position_tolerance": self.ik_position_tolerance,
            "ik_orientation_tolerance": self.ik_orientation_tolerance,
            "ik_max_iterations": self.ik_max_iterations,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if self.position_gain > 1.0 or self.velocity_gain > 1.0:
            raise ValueError(
                "position_gain and velocity_gain must be <= 1 (PyBullet motor gains), got "
                f"{self.position_gain}, {self.velocity_gain}"
            )
        frictions = (
            self.finger_lateral_friction,
            self.finger_spinning_friction,
            self.finger_rolling_friction,
            self.finger_pad_lateral_friction,
        )
        if not all(math.isfinite(f) and f >= 0.0 for f in frictions):
            raise ValueError(f"finger frictions must be finite and >= 0, got {frictions}")

    @property
    def arm_joint_names(self) -> tuple[str, ...]:
        """The 7 arm joint names, ``{arm_id}_joint1..7``."""
        return tuple(f"{self.arm_id}_joint{i}" for i in range(1, NUM_ARM_JOINTS + 1))

    @property
    def finger_joint_names(self) -> tuple[str, str]:
        """The 2 finger joint names, ``{arm_id}_finger_joint1/2``."""
        return (f"{self.arm_id}_finger_joint1", f"{self.arm_id}_finger_joint2")

    @property
    def base_link(self) -> str:
        """Name of the base link (the frame of every pose), ``{arm_id}_link0``."""
        return f"{self.arm_id}_link0"

    @property
    def hand_link(self) -> str:
        """Name of the hand link the tool tip is attached to, ``{arm_id}_hand``."""
        return f"{self.arm_id}_hand"


def _check_vector(values: tuple[float, ...], length: int, name: str) -> None:
    """Raise ValueError unless ``values`` has ``length`` finite entries."""
    if len(values) != length or not all(math.isfinite(v) for v in values):
        raise ValueError(f"{name} must be {length} finite numbers, got {values}")
