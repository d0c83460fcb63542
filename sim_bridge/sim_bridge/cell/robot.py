"""Simulated Franka Panda: kinematics, IK, gripper and a joint trajectory controller.

The robot is pybullet_data's ``franka_panda/panda.urdf`` (7 revolute arm joints, 2 prismatic
finger joints), loaded with a fixed base into a PyBullet client that the caller owns (the
:class:`~sim_bridge.cell.world.SimWorld`). Joints and links are looked up by *name*
(``f"{arm_id}_joint1..7"``, ``f"{arm_id}_finger_joint1/2"``, ``f"{arm_id}_hand"``), never by
index. Self-collision is off (PyBullet's default; adjacent Panda collision meshes overlap).

Frames and units: SI (m, rad, s). Every pose is a ``(4, 4)`` float64 homogeneous transform
*in the robot base frame* (``f"{arm_id}_link0"``) unless stated otherwise; with the default
base pose at the world origin the base frame is the world frame.

Tool tip ("TCP"): the point :data:`TOOL_TIP_OFFSET` = 0.1034 m along the ``panda_hand`` z axis,
orientation equal to the hand's. This is franka_description's ``panda_hand_tcp`` (the centre
of the fingertip pads), so the same number works on the real robot; the URDF's own
``panda_grasptarget`` (0.105 m) is not used. The physical finger ends at about 0.112 m.

Arm control mimics the franka_ros2 ``joint_trajectory_controller`` topic interface
(``/<arm_id>_arm_controller/joint_trajectory``), see :meth:`PandaRobot.set_trajectory`:

* a trajectory names all 7 arm joints (any order, mapped by name), has strictly increasing
  ``time_from_start`` and, if velocities are given, zero velocity at the last point; anything
  else raises :class:`InvalidTrajectory` and leaves the active trajectory untouched;
* ``time_from_start`` counts from the first control update after the trajectory was set (the
  JTC's ``header.stamp = 0`` semantics); the controller interpolates from the *commanded*
  state at that instant to point 0, then between the points: cubic Hermite when velocities are
  given, linear when only positions are (as the JTC does; discouraged);
* a new trajectory replaces the old one, starting from the old one's commanded state;
* after the last point the controller holds it.

The interpolated reference is sent every physics step (``apply_control``) as a PyBullet
``POSITION_CONTROL`` target with the reference velocity as feed-forward, the URDF effort limits
as maximum force and :attr:`RobotConfig.max_joint_velocity` as velocity clamp.

IK and off-line forward kinematics run on a private kinematic copy of the robot in its own
DIRECT client, so they never disturb the simulated state (and cannot perturb determinism).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet
import pybullet_data
from numpy.typing import ArrayLike, NDArray
from pybullet_utils.bullet_client import BulletClient

from sqpd_core.geometry.transforms import (
    invert_pose,
    make_pose,
    matrix_to_quat,
    pose_from_pos_quat,
)

__all__ = [
    "MAX_GRIPPER_WIDTH",
    "PANDA_HOME_JOINTS",
    "PANDA_MAX_JOINT_VELOCITY",
    "TOOL_TIP_OFFSET",
    "InvalidTrajectory",
    "PandaRobot",
    "RobotConfig",
]

FloatArray = NDArray[np.float64]

#: Home joint configuration of the authors' data generation [rad]; it parks the
#: hand behind and above the base, out of a front camera's view.
PANDA_HOME_JOINTS: tuple[float, ...] = (0.1391, -1.5436, 0.1370, -1.9155, 0.0078, 1.1054, 0.9749)
#: Distance of the tool tip (fingertip pad centre) from the ``panda_hand`` origin along hand z [m].
TOOL_TIP_OFFSET: float = 0.1034
#: Maximum gripper opening of the Franka hand [m] (2 x the 0.04 m finger joint limit).
MAX_GRIPPER_WIDTH: float = 0.08
#: Franka Panda joint velocity limits (datasheet = the URDF's) [rad/s].
PANDA_MAX_JOINT_VELOCITY: tuple[float, ...] = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)

_NUM_ARM_JOINTS = 7
_IK_REFINE_ROUNDS = 3  # unconstrained polishing rounds after the null-space solve


class InvalidTrajectory(ValueError):  # noqa: N818 - name fixed by the bridge node's contract
    """A joint trajectory the controller refuses; ``str(error)`` is the reason (for the log)."""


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
        _check_vector(self.home_joints, _NUM_ARM_JOINTS, "home_joints")
        _check_vector(self.max_joint_velocity, _NUM_ARM_JOINTS, "max_joint_velocity")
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
        )
        if not all(math.isfinite(f) and f >= 0.0 for f in frictions):
            raise ValueError(f"finger frictions must be finite and >= 0, got {frictions}")

    @property
    def arm_joint_names(self) -> tuple[str, ...]:
        """The 7 arm joint names, ``{arm_id}_joint1..7``."""
        return tuple(f"{self.arm_id}_joint{i}" for i in range(1, _NUM_ARM_JOINTS + 1))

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


@dataclass(frozen=True)
class _Trajectory:
    """A validated trajectory in the controller's joint order.

    times: (P,) float64 s from the activation instant, strictly increasing, >= 0.
    positions: (P, 7) float64 rad. velocities: (P, 7) float64 rad/s or None (linear).
    """

    times: FloatArray
    positions: FloatArray
    velocities: FloatArray | None


@dataclass(frozen=True)
class _ActiveTrajectory:
    """A trajectory bound to its start: knot 0 is the commanded state at activation.

    t0: sim time of activation [s]. dt: physics time step [s]. knot_times: (P+1,) s from t0.
    knot_positions: (P+1, 7) rad. knot_velocities: (P+1, 7) rad/s or None (linear).
    """

    t0: float
    dt: float
    knot_times: FloatArray
    knot_positions: FloatArray
    knot_velocities: FloatArray | None

    def elapsed(self, sim_time: float) -> float:
        """Time since activation [s], snapped to whole physics steps.

        Snapping makes the reference depend only on the number of steps taken, not on the
        absolute sim time (whose float rounding differs between, e.g., a push and its replay
        from a restored state), so replays are bit-identical.
        """
        return round((sim_time - self.t0) / self.dt) * self.dt

    def finished(self, sim_time: float) -> bool:
        """Whether the reference has reached its last point at ``sim_time`` [s]."""
        return self.elapsed(sim_time) >= float(self.knot_times[-1])

    def sample(self, sim_time: float) -> tuple[FloatArray, FloatArray]:
        """Reference (positions (7,) rad, velocities (7,) rad/s) at ``sim_time`` [s]."""
        tau = self.elapsed(sim_time)
        times = self.knot_times
        if tau >= times[-1]:
            return self.knot_positions[-1].copy(), np.zeros(_NUM_ARM_JOINTS)
        tau = max(tau, 0.0)
        i = int(np.searchsorted(times, tau, side="right")) - 1
        h = float(times[i + 1] - times[i])  # > 0: a zero-length first segment is skipped
        s = (tau - float(times[i])) / h
        qa, qb = self.knot_positions[i], self.knot_positions[i + 1]
        if self.knot_velocities is None:
            return qa + s * (qb - qa), (qb - qa) / h
        va, vb = self.knot_velocities[i], self.knot_velocities[i + 1]
        s2, s3 = s * s, s * s * s
        q = (
            (2 * s3 - 3 * s2 + 1) * qa
            + (s3 - 2 * s2 + s) * h * va
            + (-2 * s3 + 3 * s2) * qb
            + (s3 - s2) * h * vb
        )
        qd = (
            (6 * s2 - 6 * s) / h * qa
            + (3 * s2 - 4 * s + 1) * va
            + (-6 * s2 + 6 * s) / h * qb
            + (3 * s2 - 2 * s) * vb
        )
        return q, qd


class PandaRobot:
    """A Franka Panda in a PyBullet world, driven like franka_ros2's joint_trajectory_controller.

    The owner must call :meth:`apply_control` with the current sim time before every
    ``stepSimulation``, and :meth:`reset_controller` after restoring a saved physics state.

    Args:
        client: the PyBullet client of the world (the robot is loaded into it).
        config: robot parameters.

    Raises:
        ValueError: the URDF lacks a joint or link named after ``config.arm_id``, or the home
            configuration is outside the joint limits.
    """

    def __init__(self, client: BulletClient, config: RobotConfig) -> None:
        self._client = client
        self._config = config
        urdf = Path(config.urdf)
        if not urdf.is_absolute():
            urdf = Path(pybullet_data.getDataPath()) / urdf
        self._urdf = str(urdf)
        self._body = client.loadURDF(
            self._urdf,
            basePosition=config.base_position,
            baseOrientation=config.base_orientation,
            useFixedBase=True,
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        )
        joints, links = _name_maps(client, self._body)
        self._base_link_name = client.getBodyInfo(self._body)[0].decode()
        if self._base_link_name != config.base_link:
            raise ValueError(
                f"URDF base link is {self._base_link_name!r}, expected {config.base_link!r}"
            )
        links[self._base_link_name] = -1
        wanted = (*config.arm_joint_names, *config.finger_joint_names)
        missing = [name for name in wanted if name not in joints]
        if missing or config.hand_link not in links:
            raise ValueError(f"URDF {self._urdf} lacks {missing or [config.hand_link]}")
        self._joint_names = wanted
        self._arm = [joints[name] for name in config.arm_joint_names]
        self._fingers = [joints[name] for name in config.finger_joint_names]
        self._links = links
        self._hand = links[config.hand_link]
        info = [client.getJointInfo(self._body, j) for j in self._arm]
        self._lower = np.array([i[8] for i in info])
        self._upper = np.array([i[9] for i in info])
        self._max_force = [i[10] for i in info]
        home = np.asarray(config.home_joints)
        if np.any(home < self._lower) or np.any(home > self._upper):
            raise ValueError(f"home_joints {config.home_joints} outside the joint limits")
        for link in self._fingers:  # a joint's index is also its child link's index
            client.changeDynamics(
                self._body,
                link,
                lateralFriction=config.finger_lateral_friction,
                spinningFriction=config.finger_spinning_friction,
                rollingFriction=config.finger_rolling_friction,
            )
        # The URDF frame of the base link; getBasePositionAndOrientation would give its COM.
        self._world_T_base = pose_from_pos_quat(config.base_position, config.base_orientation)
        self._base_T_world = invert_pose(self._world_T_base)
        self._hand_T_tool = np.eye(4)
        self._hand_T_tool[2, 3] = config.tool_offset
        self._tool_T_hand = invert_pose(self._hand_T_tool)
        self._kin = _KinematicModel(self._urdf, self._arm, self._hand, self._lower, self._upper)

        self._pending: _Trajectory | None = None
        self._active: _ActiveTrajectory | None = None
        self._hold = home.copy()
        self._cmd_q = home.copy()
        self._cmd_qd = np.zeros(_NUM_ARM_JOINTS)
        self._sim_time = 0.0
        self._finger_target = config.home_gripper_width / 2.0
        self.reset_joints(home, gripper_width=config.home_gripper_width)

    # ------------------------------------------------------------------ state
    @property
    def body_id(self) -> int:
        """PyBullet body unique id of the robot in the world's client."""
        return self._body

    @property
    def config(self) -> RobotConfig:
        """The robot's parameters."""
        return self._config

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The 9 joint names: 7 arm joints then 2 finger joints (the order of every (9,) array)."""
        return self._joint_names

    @property
    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """Arm joint limits from the URDF: (lower (7,), upper (7,)) float64 rad."""
        return self._lower.copy(), self._upper.copy()

    @property
    def time_step(self) -> float:
        """The physics time step of the world's client [s]."""
        return float(self._client.getPhysicsEngineParameters()["fixedTimeStep"])

    def joint_positions(self) -> FloatArray:
        """Measured joint positions, (9,) float64: 7 arm joints [rad], 2 finger joints [m]."""
        states = self._client.getJointStates(self._body, [*self._arm, *self._fingers])
        return np.array([s[0] for s in states])

    def joint_velocities(self) -> FloatArray:
        """Measured joint velocities, (9,) float64: 7 arm joints [rad/s], 2 fingers [m/s]."""
        states = self._client.getJointStates(self._body, [*self._arm, *self._fingers])
        return np.array([s[1] for s in states])

    def gripper_width(self) -> float:
        """Measured gripper opening [m] (sum of the two finger joint positions)."""
        return float(np.sum(self.joint_positions()[_NUM_ARM_JOINTS:]))

    def reset_joints(self, q: ArrayLike, gripper_width: float | None = None) -> None:
        """Teleport the arm (and optionally the fingers) to ``q`` at rest; the arm then holds it.

        Any pending or active trajectory is discarded. This is a simulation-only operation
        (no real robot can do it): use it for scene set-up and fast transit, never for motions
        whose contacts matter.

        Args:
            q: (7,) float64 arm joint positions [rad], within the joint limits.
            gripper_width: new gripper opening [m] in [0, 0.08]; None keeps the fingers.

        Raises:
            ValueError: wrong shape, non-finite or outside the joint limits.
        """
        q = self._check_arm_positions(q, "q")
        for joint, value in zip(self._arm, q, strict=True):
            self._client.resetJointState(self._body, joint, float(value), 0.0)
        if gripper_width is not None:
            self._finger_target = self._check_width(gripper_width) / 2.0
            for joint in self._fingers:
                self._client.resetJointState(self._body, joint, self._finger_target, 0.0)
        self._hold = q.copy()
        self._pending = None
        self._active = None
        self._cmd_q = q.copy()
        self._cmd_qd = np.zeros(_NUM_ARM_JOINTS)
        self._send_motor_commands()

    def reset_controller(self) -> None:
        """Drop any trajectory; hold the *measured* arm joints and gripper opening.

        Call it after restoring a saved physics state (``restoreState`` restores joint states
        but not this controller).
        """
        measured = self.joint_positions()
        self._hold = measured[:_NUM_ARM_JOINTS]
        self._finger_target = float(np.mean(measured[_NUM_ARM_JOINTS:]))
        self._pending = None
        self._active = None
        self._cmd_q = self._hold.copy()
        self._cmd_qd = np.zeros(_NUM_ARM_JOINTS)
        self._send_motor_commands()

    # ------------------------------------------------------------- kinematics
    def link_pose(self, name: str, q: ArrayLike | None = None) -> FloatArray:
        """Pose of a URDF link frame in the base frame, (4, 4) float64 (m).

        Args:
            name: link name, e.g. ``"panda_hand"``, ``"panda_leftfinger"``, ``"panda_link0"``.
            q: (7,) float64 arm joints [rad] to evaluate at (computed on the kinematic copy,
                fingers closed); None = the simulated robot's current state.

        Raises:
            ValueError: unknown link name, or a bad ``q``.
        """
        if name not in self._links:
            raise ValueError(f"unknown link {name!r}; links: {sorted(self._links)}")
        link = self._links[name]
        if q is not None:
            return self._kin.link_pose(link, self._check_arm_positions(q, "q"))
        if link == -1:
            return np.eye(4)
        state = self._client.getLinkState(self._body, link, computeForwardKinematics=True)
        return self._base_T_world @ pose_from_pos_quat(state[4], state[5])

    def tool_pose(self, q: ArrayLike | None = None) -> FloatArray:
        """Tool-tip pose in the base frame, (4, 4) float64 (m): hand pose shifted along hand z.

        Args:
            q: (7,) float64 arm joints [rad]; None = the current state.
        """
        return self.link_pose(self._config.hand_link, q) @ self._hand_T_tool

    def solve_ik(
        self, target_pose: ArrayLike, q_seed: ArrayLike | None = None
    ) -> FloatArray | None:
        """Arm joints that put the tool tip at ``target_pose``, or None if none is found.

        PyBullet's damped-least-squares IK with the joint limits in the null space and the seed
        as rest pose (so the answer stays on the seed's branch), then unconstrained polishing
        rounds; the answer is accepted only if it is within the joint limits and its forward
        kinematics is within ``ik_position_tolerance`` / ``ik_orientation_tolerance`` of the
        target. If the seed fails, the home configuration is tried as a second seed.

        Args:
            target_pose: (4, 4) float64 tool-tip pose in the base frame (m).
            q_seed: (7,) float64 arm joints [rad] to start from; None = current positions.

        Returns:
            (7,) float64 arm joint positions [rad], or None.

        Raises:
            ValueError: ``target_pose`` is not a finite rigid (4, 4) transform, or ``q_seed``
                is not 7 finite numbers.
        """
        T = np.asarray(target_pose, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"target_pose must be a finite (4, 4) pose, got shape {T.shape}")
        hand_target = make_pose(T[:3, :3], T[:3, 3]) @ self._tool_T_hand
        seed = (
            self.joint_positions()[:_NUM_ARM_JOINTS]
            if q_seed is None
            else self._check_arm_positions(q_seed, "q_seed", check_limits=False)
        )
        seeds = [np.clip(seed, self._lower, self._upper), np.asarray(self._config.home_joints)]
        for start in seeds:
            q = self._kin.inverse(hand_target, start, self._config.ik_max_iterations)
            if q is not None and self._ik_accepts(q, T):
                return q
        return None

    def _ik_accepts(self, q: FloatArray, target: FloatArray) -> bool:
        """Whether ``q`` is within limits and reaches ``target`` (tool tip) within tolerance."""
        if np.any(q < self._lower) or np.any(q > self._upper):
            return False
        reached = self._kin.link_pose(self._hand, q) @ self._hand_T_tool
        position_error = float(np.linalg.norm(reached[:3, 3] - target[:3, 3]))
        cos_angle = (np.trace(reached[:3, :3].T @ target[:3, :3]) - 1.0) / 2.0
        angle_error = math.acos(min(1.0, max(-1.0, float(cos_angle))))
        return (
            position_error <= self._config.ik_position_tolerance
            and angle_error <= self._config.ik_orientation_tolerance
        )

    # ---------------------------------------------------------------- gripper
    def set_gripper(self, width: float) -> None:
        """Command the gripper opening; both fingers move symmetrically (width/2 each).

        The fingers are position-controlled with ``gripper_force`` and ``gripper_max_speed``;
        closing on an object stops at the object. This is the sim's gripper interface (the real
        one is franka_gripper's move/grasp actions, see the bridge node).

        Args:
            width: target opening [m], in [0, 0.08].

        Raises:
            ValueError: width outside [0, 0.08] or not finite.
        """
        self._finger_target = self._check_width(width) / 2.0
        self._send_finger_commands()

    # ------------------------------------------------------------- trajectory
    def set_trajectory(
        self,
        joint_names: list[str],
        times: ArrayLike,
        positions: ArrayLike,
        velocities: ArrayLike | None = None,
    ) -> None:
        """Replace the arm trajectory (franka_ros2 joint_trajectory_controller semantics).

        The trajectory starts at the next :meth:`apply_control`, from the commanded state at
        that instant (the active reference, or the held position), and reaches point ``k`` at
        ``times[k]`` seconds after it. A ``times[0]`` of 0 jumps to point 0.

        Args:
            joint_names: the 7 arm joint names, in the column order of ``positions``.
            times: (P,) float64 time_from_start [s], P >= 1, >= 0, strictly increasing.
            positions: (P, 7) float64 joint positions [rad], within the joint limits.
            velocities: (P, 7) float64 joint velocities [rad/s] with an all-zero last row
                (cubic Hermite interpolation), or None (linear interpolation).

        Raises:
            InvalidTrajectory: with the reason; the current motion continues unchanged.
        """
        self._pending = self._validate(joint_names, times, positions, velocities)

    def apply_control(self, sim_time: float) -> None:
        """Send the motor targets for the step that starts at ``sim_time`` [s]."""
        self._sim_time = float(sim_time)
        if self._pending is not None:
            self._activate(self._pending)
            self._pending = None
        if self._active is not None:
            self._cmd_q, self._cmd_qd = self._active.sample(self._sim_time)
        else:
            self._cmd_q, self._cmd_qd = self._hold.copy(), np.zeros(_NUM_ARM_JOINTS)
        self._send_motor_commands()

    def trajectory_done(self) -> bool:
        """True if no trajectory is pending and the last one (if any) has finished.

        Finished = the reference reached its last point and every arm joint is within
        ``tracking_tolerance`` of it (the push executor's completion criterion; the real JTC's
        goal tolerances default to unchecked).
        """
        if self._pending is not None:
            return False
        if self._active is None:
            return True
        if not self._active.finished(self._sim_time):
            return False
        final = self._active.knot_positions[-1]
        measured = self.joint_positions()[:_NUM_ARM_JOINTS]
        return bool(np.max(np.abs(final - measured)) <= self._config.tracking_tolerance)

    def tracking_error(self) -> FloatArray:
        """Commanded minus measured arm positions, (7,) float64 rad (last control update)."""
        return self._cmd_q - self.joint_positions()[:_NUM_ARM_JOINTS]

    def commanded_positions(self) -> FloatArray:
        """The reference sent at the last control update, (7,) float64 rad."""
        return self._cmd_q.copy()

    # ---------------------------------------------------------------- helpers
    def _validate(
        self,
        joint_names: list[str],
        times: ArrayLike,
        positions: ArrayLike,
        velocities: ArrayLike | None,
    ) -> _Trajectory:
        """Check a trajectory message and reorder it to the controller's joints."""
        names = list(joint_names)
        expected = self._config.arm_joint_names
        if not names:
            raise InvalidTrajectory("empty joint_names")
        unknown = [n for n in names if n not in expected]
        if unknown:
            raise InvalidTrajectory(f"unknown joints {unknown}; expected {list(expected)}")
        if len(set(names)) != len(names):
            raise InvalidTrajectory(f"duplicate joint names in {names}")
        missing = [n for n in expected if n not in names]
        if missing:
            raise InvalidTrajectory(f"missing joints {missing}; all 7 arm joints are required")
        t = np.asarray(times, dtype=np.float64)
        if t.ndim != 1 or t.size == 0:
            raise InvalidTrajectory(f"times must be a non-empty (P,) array, got shape {t.shape}")
        num_points = t.size
        q = np.asarray(positions, dtype=np.float64)
        if q.shape != (num_points, _NUM_ARM_JOINTS):
            raise InvalidTrajectory(
                f"positions must be ({num_points}, 7) to match times, got {q.shape}"
            )
        if not np.all(np.isfinite(t)) or not np.all(np.isfinite(q)):
            raise InvalidTrajectory("times and positions must be finite (NaN or inf found)")
        if t[0] < 0.0:
            raise InvalidTrajectory(f"time_from_start must be >= 0, got {t[0]}")
        if np.any(np.diff(t) <= 0.0):
            k = int(np.argmax(np.diff(t) <= 0.0))
            raise InvalidTrajectory(
                f"time_from_start not strictly increasing at point {k + 1}: {t[k]} -> {t[k + 1]}"
            )
        order = [names.index(n) for n in expected]
        q = q[:, order]
        below, above = q < self._lower, q > self._upper
        if np.any(below | above):
            k, j = map(int, np.argwhere(below | above)[0])
            raise InvalidTrajectory(
                f"point {k}: {expected[j]} = {q[k, j]:.4f} rad outside the limits "
                f"[{self._lower[j]:.4f}, {self._upper[j]:.4f}]"
            )
        v = None
        if velocities is not None:
            v = np.asarray(velocities, dtype=np.float64)
            if v.shape != (num_points, _NUM_ARM_JOINTS):
                raise InvalidTrajectory(
                    f"velocities must be ({num_points}, 7) or empty, got {v.shape}"
                )
            if not np.all(np.isfinite(v)):
                raise InvalidTrajectory("velocities must be finite (NaN or inf found)")
            v = v[:, order]
            if np.any(v[-1] != 0.0):
                raise InvalidTrajectory(
                    f"velocity at the last point must be zero, got {v[-1].tolist()}"
                )
        return _Trajectory(times=t, positions=q, velocities=v)

    def _activate(self, trajectory: _Trajectory) -> None:
        """Bind a validated trajectory to the current commanded state and sim time."""
        if self._active is not None:
            start_q, start_qd = self._active.sample(self._sim_time)
        else:
            start_q, start_qd = self._hold.copy(), np.zeros(_NUM_ARM_JOINTS)
        knot_velocities = None
        if trajectory.velocities is not None:
            knot_velocities = np.vstack([start_qd, trajectory.velocities])
        self._active = _ActiveTrajectory(
            t0=self._sim_time,
            dt=self.time_step,
            knot_times=np.concatenate([[0.0], trajectory.times]),
            knot_positions=np.vstack([start_q, trajectory.positions]),
            knot_velocities=knot_velocities,
        )

    def _send_motor_commands(self) -> None:
        """Send the current arm reference and the finger target to the motors."""
        cfg = self._config
        for i, joint in enumerate(self._arm):
            self._client.setJointMotorControl2(
                self._body,
                joint,
                pybullet.POSITION_CONTROL,
                targetPosition=float(self._cmd_q[i]),
                targetVelocity=float(self._cmd_qd[i]),
                positionGain=cfg.position_gain,
                velocityGain=cfg.velocity_gain,
                force=self._max_force[i],
                maxVelocity=cfg.max_joint_velocity[i],
            )
        self._send_finger_commands()

    def _send_finger_commands(self) -> None:
        """Send the finger position target (both fingers, width/2 each)."""
        for joint in self._fingers:
            self._client.setJointMotorControl2(
                self._body,
                joint,
                pybullet.POSITION_CONTROL,
                targetPosition=self._finger_target,
                force=self._config.gripper_force,
                maxVelocity=self._config.gripper_max_speed,
            )

    def _check_arm_positions(
        self, q: ArrayLike, name: str, check_limits: bool = True
    ) -> FloatArray:
        """Validated (7,) float64 arm joint positions."""
        a = np.asarray(q, dtype=np.float64)
        if a.shape != (_NUM_ARM_JOINTS,) or not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be 7 finite joint positions, got {a.shape} {a}")
        if check_limits and (np.any(a < self._lower) or np.any(a > self._upper)):
            raise ValueError(f"{name} = {a.tolist()} outside the joint limits")
        return a.copy()

    @staticmethod
    def _check_width(width: float) -> float:
        """Validated gripper width [m]."""
        w = float(width)
        if not (math.isfinite(w) and 0.0 <= w <= MAX_GRIPPER_WIDTH):
            raise ValueError(f"gripper width must be in [0, {MAX_GRIPPER_WIDTH}] m, got {width}")
        return w


def _name_maps(client: BulletClient, body: int) -> tuple[dict[str, int], dict[str, int]]:
    """(joint name -> joint index, child link name -> link index) of a multibody."""
    joints: dict[str, int] = {}
    links: dict[str, int] = {}
    for j in range(client.getNumJoints(body)):
        info = client.getJointInfo(body, j)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
    return joints, links


class _KinematicModel:
    """A private copy of the robot (own DIRECT client, base at the origin) for IK and FK.

    Poses here are directly in the base frame. Finger joints stay at 0.

    Args:
        urdf: absolute URDF path. arm: the 7 arm joint indices. hand: hand link index.
        lower, upper: (7,) float64 arm joint limits [rad].
    """

    def __init__(
        self, urdf: str, arm: list[int], hand: int, lower: FloatArray, upper: FloatArray
    ) -> None:
        self._client = BulletClient(pybullet.DIRECT)
        self._body = self._client.loadURDF(urdf, useFixedBase=True)
        self._arm = arm
        self._hand = hand
        self._lower = lower
        self._upper = upper
        num_dofs = sum(
            self._client.getJointInfo(self._body, j)[2] != pybullet.JOINT_FIXED
            for j in range(self._client.getNumJoints(self._body))
        )
        self._extra = num_dofs - len(arm)  # the finger dofs, listed after the arm in PyBullet

    def _set(self, q: FloatArray) -> None:
        for joint, value in zip(self._arm, q, strict=True):
            self._client.resetJointState(self._body, joint, float(value), 0.0)

    def link_pose(self, link: int, q: FloatArray) -> FloatArray:
        """Pose (4, 4) of a link frame in the base frame at arm joints ``q`` (7,) rad."""
        if link == -1:
            return np.eye(4)
        self._set(q)
        state = self._client.getLinkState(self._body, link, computeForwardKinematics=True)
        return pose_from_pos_quat(state[4], state[5])

    def inverse(
        self, hand_target: FloatArray, seed: FloatArray, iterations: int
    ) -> FloatArray | None:
        """Arm joints (7,) rad placing the hand link at ``hand_target`` (4, 4), unverified."""
        position = hand_target[:3, 3].tolist()
        orientation = matrix_to_quat(hand_target[:3, :3]).tolist()
        pad = [0.0] * self._extra
        self._set(seed)
        q = self._client.calculateInverseKinematics(
            self._body,
            self._hand,
            position,
            orientation,
            lowerLimits=[*self._lower, *pad],
            upperLimits=[*self._upper, *pad],
            jointRanges=[*(self._upper - self._lower), *[1.0] * self._extra],
            restPoses=[*seed, *pad],
            maxNumIterations=iterations,
            residualThreshold=1e-6,
        )
        result = np.array(q[: len(self._arm)])
        for _ in range(_IK_REFINE_ROUNDS):
            self._set(np.clip(result, self._lower, self._upper))
            q = self._client.calculateInverseKinematics(
                self._body,
                self._hand,
                position,
                orientation,
                maxNumIterations=iterations,
                residualThreshold=1e-8,
            )
            result = np.array(q[: len(self._arm)])
        return result if np.all(np.isfinite(result)) else None
