"""Simulated Franka Panda: gripper, kinematics queries and a joint trajectory controller.

The robot is pybullet_data's ``franka_panda/panda.urdf`` (7 revolute arm joints, 2 prismatic
finger joints), loaded with a fixed base into a PyBullet client that the caller owns (the
:class:`~sim_bridge.cell.world.SimWorld`). Joints and links are looked up by *name*
(``f"{arm_id}_joint1..7"``, ``f"{arm_id}_finger_joint1/2"``, ``f"{arm_id}_hand"``), never by
index. Self-collision is off (PyBullet's default; adjacent Panda collision meshes overlap).
Parameters and constants (tool tip, home joints) are in :mod:`sim_bridge.cell.robot_config`.

Frames and units: SI (m, rad, s). Every pose is a ``(4, 4)`` float64 homogeneous transform
*in the robot base frame* (``f"{arm_id}_link0"``) unless stated otherwise; with the default
base pose at the world origin the base frame is the world frame.

Arm control mimics the franka_ros2 ``joint_trajectory_controller`` topic interface
(``/<arm_id>_arm_controller/joint_trajectory``), see :meth:`PandaRobot.set_trajectory` and
:mod:`sim_bridge.cell.trajectory`:

* a trajectory names all 7 arm joints (any order, mapped by name), has strictly increasing
  ``time_from_start`` and, if velocities are given, zero velocity at the last point; anything
  else raises :class:`~sim_bridge.cell.trajectory.InvalidTrajectory` and leaves the active
  trajectory untouched;
* ``time_from_start`` counts from the first control update after the trajectory was set (the
  JTC's ``header.stamp = 0`` semantics); the controller interpolates from the *commanded*
  state at that instant to point 0, then between the points: cubic Hermite when velocities are
  given, linear when only positions are (as the JTC does; discouraged);
* a new trajectory replaces the old one, starting from the old one's commanded state;
* after the last point the controller holds it.

The interpolated reference is sent every physics step (``apply_control``) as a PyBullet
``POSITION_CONTROL`` target with the reference velocity as feed-forward, the URDF effort limits
as maximum force and :attr:`RobotConfig.max_joint_velocity` as velocity clamp.

IK and off-line forward kinematics run on a private kinematic copy of the robot
(:class:`~sim_bridge.cell.kinematics.KinematicModel`), so they never disturb the simulated state.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim_bridge.cell.kinematics import KinematicModel, name_maps
from sim_bridge.cell.robot_config import MAX_GRIPPER_WIDTH, NUM_ARM_JOINTS, RobotConfig
from sim_bridge.cell.trajectory import ActiveTrajectory, ValidatedTrajectory, validate_trajectory
from sim_bridge.quiet import BulletClient, pybullet, pybullet_data
from sqpd_core.geometry.transforms import invert_pose, make_pose, pose_from_pos_quat

__all__ = ["PandaRobot"]

FloatArray = NDArray[np.float64]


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
        joints, links = name_maps(client, self._body)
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
        self._pads = False  # the fingers touch with their pads (a grasp), else outer faces
        # The URDF frame of the base link; getBasePositionAndOrientation would give its COM.
        self._world_T_base = pose_from_pos_quat(config.base_position, config.base_orientation)
        self._base_T_world = invert_pose(self._world_T_base)
        self._hand_T_tool = np.eye(4)
        self._hand_T_tool[2, 3] = config.tool_offset
        self._tool_T_hand = invert_pose(self._hand_T_tool)
        self._kin = KinematicModel(self._urdf, self._arm, self._hand, self._lower, self._upper)

        self._pending: ValidatedTrajectory | None = None
        self._active: ActiveTrajectory | None = None
        self._hold = home.copy()
        self._cmd_q = home.copy()
        self._cmd_qd = np.zeros(NUM_ARM_JOINTS)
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
        return float(np.sum(self.joint_positions()[NUM_ARM_JOINTS:]))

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
        self._cmd_qd = np.zeros(NUM_ARM_JOINTS)
        self._send_motor_commands()

    def reset_controller(self) -> None:
        """Drop any trajectory; hold the *measured* arm joints and gripper opening.

        Call it after restoring a saved physics state (``restoreState`` restores joint states
        but not this controller).
        """
        measured = self.joint_positions()
        self._hold = measured[:NUM_ARM_JOINTS]
        self._finger_target = float(np.mean(measured[NUM_ARM_JOINTS:]))
        self._pending = None
        self._active = None
        self._cmd_q = self._hold.copy()
        self._cmd_qd = np.zeros(NUM_ARM_JOINTS)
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
            self.joint_positions()[:NUM_ARM_JOINTS]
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
    def set_gripper(self, width: float, grasp: bool = False) -> None:
        """Command the gripper opening; both fingers move symmetrically (width/2 each).

        The fingers are position-controlled with ``gripper_force`` and ``gripper_max_speed``;
        closing on an object stops at the object. This is the sim's gripper interface (the real
        one is franka_gripper's move/grasp actions, see the bridge node).

        Args:
            width: target opening [m], in [0, 0.08].
            grasp: True for a grasp: the fingers hold with their pads
                (``finger_pad_lateral_friction``) until a command with False (a move, the
                closed fingers of a push: ``finger_lateral_friction``).

        Raises:
            ValueError: width outside [0, 0.08] or not finite.
        """
        self._finger_target = self._check_width(width) / 2.0
        if grasp != self._pads:
            friction = (self._config.finger_pad_lateral_friction if grasp
                        else self._config.finger_lateral_friction)
            for link in self._fingers:
                self._client.changeDynamics(self._body, link, lateralFriction=friction)
            self._pads = grasp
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
        self._pending = validate_trajectory(
            joint_names,
            times,
            positions,
            velocities,
            self._config.arm_joint_names,
            self._lower,
            self._upper,
        )

    def apply_control(self, sim_time: float) -> None:
        """Send the motor targets for the step that starts at ``sim_time`` [s]."""
        self._sim_time = float(sim_time)
        if self._pending is not None:
            self._activate(self._pending)
            self._pending = None
        if self._active is not None:
            self._cmd_q, self._cmd_qd = self._active.sample(self._sim_time)
        else:
            self._cmd_q, self._cmd_qd = self._hold.copy(), np.zeros(NUM_ARM_JOINTS)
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
        measured = self.joint_positions()[:NUM_ARM_JOINTS]
        return bool(np.max(np.abs(final - measured)) <= self._config.tracking_tolerance)

    def tracking_error(self) -> FloatArray:
        """Commanded minus measured arm positions, (7,) float64 rad (last control update)."""
        return self._cmd_q - self.joint_positions()[:NUM_ARM_JOINTS]

    def commanded_positions(self) -> FloatArray:
        """The reference sent at the last control update, (7,) float64 rad."""
        return self._cmd_q.copy()

    # ---------------------------------------------------------------- helpers
    def _activate(self, trajectory: ValidatedTrajectory) -> None:
        """Bind a validated trajectory to the current commanded state and sim time."""
        if self._active is not None:
            start_q, start_qd = self._active.sample(self._sim_time)
        else:
            start_q, start_qd = self._hold.copy(), np.zeros(NUM_ARM_JOINTS)
        self._active = ActiveTrajectory.start(
            trajectory, self._sim_time, self.time_step, start_q, start_qd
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
        if a.shape != (NUM_ARM_JOINTS,) or not np.all(np.isfinite(a)):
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
