"""Kinematics of the Panda URDF on a private PyBullet copy: name lookup, forward kinematics, IK.

IK and off-line forward kinematics run on a kinematic copy of the robot in its own DIRECT
client (:class:`KinematicModel`), so they never disturb the simulated state (and cannot perturb
determinism). Poses are (4, 4) float64 homogeneous transforms in the robot base frame [m].
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sim_bridge.quiet import BulletClient, connect_direct, pybullet
from sqpd_core.geometry.transforms import matrix_to_quat, pose_from_pos_quat

__all__ = ["KinematicModel", "name_maps"]

FloatArray = NDArray[np.float64]

_IK_REFINE_ROUNDS = 3  # unconstrained polishing rounds after the null-space solve


def name_maps(client: BulletClient, body: int) -> tuple[dict[str, int], dict[str, int]]:
    """(joint name -> joint index, child link name -> link index) of a multibody."""
    joints: dict[str, int] = {}
    links: dict[str, int] = {}
    for j in range(client.getNumJoints(body)):
        info = client.getJointInfo(body, j)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
    return joints, links


class KinematicModel:
    """A private copy of the robot (own DIRECT client, base at the origin) for IK and FK.

    Poses here are directly in the base frame. Finger joints stay at 0.

    Args:
        urdf: absolute URDF path. arm: the 7 arm joint indices. hand: hand link index.
        lower, upper: (7,) float64 arm joint limits [rad].
    """

    def __init__(
        self, urdf: str, arm: list[int], hand: int, lower: FloatArray, upper: FloatArray
    ) -> None:
        self._client = connect_direct()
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
