"""Franka Panda and FR3 forward kinematics, a pinocchio model built from Franka's DH table.

No Franka URDF ships on PyPI, so the model is built in code from the published kinematic
parameters (Franka's "Robot and interface specifications"): the modified (Craig) Denavit-Hartenberg
table of joints 1-7, the flange ``<arm_id>_link8`` at d = 0.107 m along joint 7's z axis, and the
Franka Hand ``<arm_id>_hand`` rotated -45 deg (-pi/4 rad) about the flange z axis. The Panda and
the FR3 share these kinematics; their joint position and velocity limits differ
(:data:`FRANKA_LIMITS`).

Modified DH: the transform from frame i-1 to frame i is
``RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i)``; ``RotZ(theta_i)`` is the joint.

Frames: ``<arm_id>_link0`` is the robot base (the world frame of the cell, z up); poses are
(4, 4) float64 homogeneous transforms base -> frame [m]. Joint vectors are (7,) float64 [rad] in
the order ``<arm_id>_joint1..7``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

__all__ = ["ARM_IDS", "FRANKA_LIMITS", "NUM_JOINTS", "FrankaArm", "JointLimits", "arm_model"]

FloatArray = NDArray[np.float64]

#: Arm joints of a Franka arm.
NUM_JOINTS = 7

#: Modified DH rows (a_{i-1} [m], d_i [m], alpha_{i-1} [rad]) of joints 1..7.
_DH_ROWS: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
)
#: Flange offset along joint 7's z axis [m].
_FLANGE_D = 0.107
#: Rotation of the Franka Hand about the flange z axis [rad].
_HAND_YAW = -math.pi / 4
#: Rows per block of the vectorised FK: a block's arrays stay in the CPU cache, which makes
#: it about 10x faster per row than one pass over 10^5 rows.
_BLOCK = 2048


@dataclass(frozen=True)
class JointLimits:
    """Joint position and velocity limits of one arm, in the order joint1..7."""

    lower: tuple[float, ...]  # [rad]
    upper: tuple[float, ...]  # [rad]
    velocity: tuple[float, ...]  # largest |joint velocity| [rad/s]

    def __post_init__(self) -> None:
        for name in ("lower", "upper", "velocity"):
            values = getattr(self, name)
            if len(values) != NUM_JOINTS or not all(map(math.isfinite, values)):
                raise ValueError(f"{name} must be {NUM_JOINTS} finite numbers, got {values}")
        if not all(lo < hi for lo, hi in zip(self.lower, self.upper, strict=True)):
            raise ValueError(f"lower {self.lower} must be below upper {self.upper} joint-wise")
        if not all(v > 0 for v in self.velocity):
            raise ValueError(f"velocity limits must be > 0 [rad/s], got {self.velocity}")


#: Joint limits Franka documents for each arm (Panda: the FCI's "Robot and interface
#: specifications"; FR3: "Limits for Franka Research 3", the position-independent ones).
FRANKA_LIMITS: MappingProxyType[str, JointLimits] = MappingProxyType({
    "panda": JointLimits(
        lower=(-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973),
        upper=(2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973),
        velocity=(2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100),
    ),
    "fr3": JointLimits(
        lower=(-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159),
        upper=(2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159),
        velocity=(2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26),
    ),
})
#: The arms :func:`arm_model` builds.
ARM_IDS: tuple[str, ...] = tuple(FRANKA_LIMITS)


def _modified_dh(a: float, d: float, alpha: float) -> pin.SE3:
    """RotX(alpha) TransX(a) TransZ(d): a joint placement of the modified DH convention."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    return pin.SE3(rotation, np.array([a, 0.0, 0.0]) + rotation @ np.array([0.0, 0.0, d]))


class FrankaArm:
    """One Franka arm's kinematic model: joint names, limits and forward kinematics.

    Not thread-safe: FK writes into one ``pinocchio.Data`` owned by the instance.

    Args:
        arm_id: ``panda`` or ``fr3`` (:data:`ARM_IDS`); prefixes joint and frame names.

    Raises:
        ValueError: an unknown ``arm_id``.
    """

    def __init__(self, arm_id: str) -> None:
        if arm_id not in FRANKA_LIMITS:
            raise ValueError(f"arm_id {arm_id!r} unknown; one of {', '.join(ARM_IDS)}")
        self.arm_id = arm_id
        self.limits = FRANKA_LIMITS[arm_id]
        self.joint_names: tuple[str, ...] = tuple(f"{arm_id}_joint{i}"
                                                  for i in range(1, NUM_JOINTS + 1))
        self.base_frame = f"{arm_id}_link0"
        self.hand_frame = f"{arm_id}_hand"
        self.model = self._build()
        self._data = self.model.createData()
        self._hand_id = self.model.getFrameId(self.hand_frame)
        # (4, 4) placements of joints 1..7 in their parents and of the hand in joint 7's frame.
        self._placements = [np.array(self.model.jointPlacements[i].homogeneous)
                            for i in range(1, NUM_JOINTS + 1)]
        self._hand_placement = np.array(self.model.frames[self._hand_id].placement.homogeneous)

    def _build(self) -> pin.Model:
        model = pin.Model()
        model.name = self.arm_id
        parent = 0
        frame = model.addFrame(pin.Frame(self.base_frame, 0, 0, pin.SE3.Identity(),
                                         pin.FrameType.BODY))
        for i, (a, d, alpha) in enumerate(_DH_ROWS):
            parent = model.addJoint(
                parent, pin.JointModelRZ(), _modified_dh(a, d, alpha), self.joint_names[i],
                np.array([87.0 if i < 4 else 12.0]),  # max effort [N m], the datasheet's
                np.array([self.limits.velocity[i]]),
                np.array([self.limits.lower[i]]), np.array([self.limits.upper[i]]))
            frame = model.addFrame(pin.Frame(f"{self.arm_id}_link{i + 1}", parent, frame,
                                             pin.SE3.Identity(), pin.FrameType.BODY))
        flange = pin.SE3(np.eye(3), np.array([0.0, 0.0, _FLANGE_D]))
        frame = model.addFrame(pin.Frame(f"{self.arm_id}_link8", parent, frame, flange,
                                         pin.FrameType.OP_FRAME))
        c, s = math.cos(_HAND_YAW), math.sin(_HAND_YAW)
        hand = flange * pin.SE3(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]),
                                np.zeros(3))
        model.addFrame(pin.Frame(self.hand_frame, parent, frame, hand, pin.FrameType.OP_FRAME))
        return model

    def frame_pose(self, frame: str, q: ArrayLike) -> FloatArray:
        """(4, 4) float64 pose base -> ``frame`` [m] at joints ``q`` (7,) [rad].

        Frames: ``<arm_id>_link0..8`` (0 = the base, 8 = the flange) and ``<arm_id>_hand``.

        Raises:
            ValueError: an unknown frame, or ``q`` not 7 finite numbers.
        """
        if not self.model.existFrame(frame):
            raise ValueError(f"unknown frame {frame!r} of the {self.arm_id} model")
        return self._pose(self.model.getFrameId(frame), q)

    def hand_pose(self, q: ArrayLike) -> FloatArray:
        """(4, 4) float64 pose base -> ``<arm_id>_hand`` [m] at joints ``q`` (7,) [rad].

        Raises:
            ValueError: ``q`` is not 7 finite numbers.
        """
        return self._pose(self._hand_id, q)

    def within_limits(self, q: ArrayLike) -> bool:
        """Whether joints ``q`` (7,) [rad] lie inside the position limits (inclusive)."""
        values = self._joints(q)
        return bool(np.all(values >= self.limits.lower) and np.all(values <= self.limits.upper))

    def hand_poses(self, q: ArrayLike) -> FloatArray:
        """Vectorised :meth:`hand_pose`: (M, 4, 4) float64 poses base -> ``<arm_id>_hand`` [m]
        at (M, 7) float64 joints [rad] (numpy, thread-safe, no pinocchio call per row)."""
        return self._chain(q)[1]

    def hand_jacobians(self, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Hand poses and geometric Jacobians at (M, 7) float64 joints [rad].

        Returns:
            ``(poses, jacobians)``: (M, 4, 4) float64 hand poses, base frame [m], and (M, 6, 7)
            float64 Jacobians of the hand origin's linear velocity [m/s] (rows 0-2) and the
            hand's angular velocity [rad/s] (rows 3-5), both in the base frame, per joint rate.
        """
        frames, hand = self._chain(q)
        axes = frames[:, :, :3, 2]  # (M, 7, 3) joint axes (each joint turns about its z)
        lever = hand[:, None, :3, 3] - frames[:, :, :3, 3]  # (M, 7, 3)
        jacobians = np.empty((len(hand), 6, NUM_JOINTS))
        for row, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):  # axes x lever, by component
            jacobians[:, row] = axes[:, :, a] * lever[:, :, b] - axes[:, :, b] * lever[:, :, a]
        jacobians[:, 3:] = axes.transpose(0, 2, 1)
        return hand, jacobians

    def _chain(self, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(M, 7, 4, 4) float64 joint frames (after each joint's rotation) and (M, 4, 4) hand
        poses at (M, 7) joints, from the model's joint placements (the DH table)."""
        values = np.asarray(q, dtype=np.float64)
        if values.ndim != 2 or values.shape[1] != NUM_JOINTS or not np.all(np.isfinite(values)):
            raise ValueError(f"q must be (M, {NUM_JOINTS}) finite joint angles [rad], got shape "
                             f"{values.shape}")
        frames = np.empty((len(values), NUM_JOINTS, 4, 4))
        hands = np.empty((len(values), 4, 4))
        for first in range(0, len(values), _BLOCK):
            rows = slice(first, first + _BLOCK)
            hands[rows] = self._chain_block(values[rows], frames[rows])
        return frames, hands

    def _chain_block(self, q: FloatArray, frames: FloatArray) -> FloatArray:
        """:meth:`_chain` of (B, 7) joints: fills ``frames`` (B, 7, 4, 4), returns the hands."""
        m = len(q)
        pose = np.broadcast_to(self._placements[0], (m, 4, 4))
        c, s = np.cos(q), np.sin(q)
        for i in range(NUM_JOINTS):
            if i:  # (B, 4, 4) @ (4, 4) as one (4B, 4) @ (4, 4) product
                pose = (pose.reshape(-1, 4) @ self._placements[i]).reshape(m, 4, 4)
            x, y = pose[:, :, 0], pose[:, :, 1]
            frame = frames[:, i]
            frame[:, :, 0] = c[:, i, None] * x + s[:, i, None] * y  # pose @ RotZ(q_i)
            frame[:, :, 1] = c[:, i, None] * y - s[:, i, None] * x
            frame[:, :, 2:] = pose[:, :, 2:]
            pose = frame
        return (pose.reshape(-1, 4) @ self._hand_placement).reshape(m, 4, 4)

    def _joints(self, q: ArrayLike) -> FloatArray:
        values = np.asarray(q, dtype=np.float64)
        if values.shape != (NUM_JOINTS,) or not np.all(np.isfinite(values)):
            raise ValueError(f"q must be {NUM_JOINTS} finite joint angles [rad], got {q!r}")
        return values

    def _pose(self, frame_id: int, q: ArrayLike) -> FloatArray:
        pin.framesForwardKinematics(self.model, self._data, self._joints(q))
        return np.array(self._data.oMf[frame_id].homogeneous, dtype=np.float64)


def arm_model(arm_id: str) -> FrankaArm:
    """The kinematic model of the Franka arm ``arm_id`` (``panda`` or ``fr3``).

    Raises:
        ValueError: an unknown ``arm_id``.
    """
    return FrankaArm(arm_id)
