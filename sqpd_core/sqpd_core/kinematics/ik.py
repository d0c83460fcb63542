"""Inverse kinematics of the Franka hand: vectorised damped least squares on the arm model.

The error is the hand's position error and the rotation vector of ``R_target R^T`` (base
frame), the step ``dq = J^T (J J^T + damping^2 I)^-1 e`` with the hand's geometric Jacobian
(:meth:`~sqpd_core.kinematics.franka.FrankaArm.hand_jacobians`); joints are clipped to the arm's
position limits after every step, so a returned solution is always within them. Many targets
are solved at once (:func:`solve_hand_ik_batch`), each row stopping at its tolerance;
:func:`solve_hand_ik_seeded` tries the seeds of :func:`ik_seeds` in turn.

With ``stall_iterations`` set, a row whose error (position [m] plus orientation [rad]) has not
fallen below ``1 - stall_gain`` times its best of ``stall_iterations`` iterations before is
given up: out of reach or pinned at a joint limit, it would spend the whole ``max_iterations``
without converging. It is off by default and on in the grasp checks
(:data:`~sqpd_core.planning.grasp.GRASP_IK`), where most IK time went into candidates out of
reach. Measured with 30 iterations and 1 % against the plain cap, on hand poses of random
configurations over the whole joint range (:func:`solve_hand_ik_seeded`): seed 3, 200 poses:
189 of the 190 solved stay solved (panda; fr3 181 of 182), with 2.3 (fr3 2.2) times fewer
iterations; seed 5, 150 poses: 145 of 145.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sqpd_core.geometry import matrix_to_quat
from sqpd_core.kinematics.franka import NUM_JOINTS, FrankaArm

#: A conventional "ready" configuration of the Franka arms [rad], inside both arms' limits.
READY_JOINTS = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)


@dataclass(frozen=True)
class IKConfig:
    """Damped least-squares settings and the acceptance of a solution."""

    max_iterations: int = 150  # per seed
    damping: float = 1e-2  # damping factor of the least squares [-]
    position_tolerance: float = 1e-3  # accepted hand position error [m]
    orientation_tolerance: float = 1e-2  # accepted hand orientation error [rad]
    #: A seed is given up when its error fell by less than ``stall_gain`` over this many
    #: iterations (module docstring); 0 = never, run to ``max_iterations``.
    stall_iterations: int = 0
    stall_gain: float = 0.01  # the fall that counts as progress, fraction of the error [-]

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if self.stall_iterations < 0:
            raise ValueError(f"stall_iterations must be >= 0 (0 = off), got "
                             f"{self.stall_iterations}")
        if not 0.0 <= self.stall_gain < 1.0:
            raise ValueError(f"stall_gain must lie in [0, 1), got {self.stall_gain}")
        for name in ("damping", "position_tolerance", "orientation_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")


def ik_seeds(arm: FrankaArm, target: np.ndarray) -> np.ndarray:
    """Start configurations for a hand target: the ready pose turned towards the target.

    Args:
        target: (4, 4) float64 hand pose, base frame.

    Returns:
        (3, 7) float64 seeds [rad] within the arm's limits: joint 1 aims at the target and
        joint 7 takes the target's hand yaw (and that yaw +- pi/2).
    """
    q1 = math.atan2(target[1, 3], target[0, 3])
    hand_yaw = math.atan2(target[1, 0], target[0, 0])
    seeds = np.tile(np.array(READY_JOINTS), (3, 1))
    seeds[:, 0] = q1
    # Top-down, joint 7 turns the hand about the vertical in the opposite sense of the yaw.
    spin = READY_JOINTS[6] + q1 - hand_yaw
    spin = (spin + math.pi / 2) % math.pi - math.pi / 2  # the hand is symmetric under pi
    seeds[:, 6] = spin + np.array([0.0, math.pi / 2, -math.pi / 2])
    return np.clip(seeds, arm.limits.lower, arm.limits.upper)


@dataclass(frozen=True)
class BatchIKResult:
    """Outcome of :func:`solve_hand_ik_batch`, one row per target.

    Attributes:
        success: (M,) bool, the tolerances of :class:`IKConfig` are met.
        q: (M, 7) float64 joints [rad], within the arm's limits (the last iterate).
        position_error: (M,) float64 [m]. orientation_error: (M,) float64 [rad].
        iterations: (M,) int64 Jacobian steps each row took.
    """

    success: np.ndarray
    q: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    iterations: np.ndarray


def _rotation_vectors(R: np.ndarray) -> np.ndarray:
    """(M, 3) float64 rotation vectors [rad] (axis times angle in [0, pi]) of (M, 3, 3)
    rotations: from the trace and the skew part, via the quaternion near a half-turn."""
    skew = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]],
                    axis=1)
    sine = np.linalg.norm(skew, axis=1) / 2.0
    cosine = (R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0) / 2.0
    angle = np.arctan2(sine, cosine)
    scale = np.where(sine > 1e-9, angle / np.maximum(2.0 * sine, 1e-18), 0.5)
    vectors = skew * scale[:, None]
    flip = cosine < -0.9  # the skew part vanishes towards pi: take the axis from the quaternion
    if np.any(flip):
        quaternions = matrix_to_quat(R[flip])
        norm = np.maximum(np.linalg.norm(quaternions[:, :3], axis=1, keepdims=True), 1e-18)
        vectors[flip] = quaternions[:, :3] / norm * (2.0 * np.arctan2(
            norm, quaternions[:, 3:]))
    return vectors


def solve_hand_ik_batch(arm: FrankaArm, targets: np.ndarray, seeds: np.ndarray,
                        config: IKConfig, max_iterations: int | None = None,
                        limit_margin: float = 0.0) -> BatchIKResult:
    """Vectorised damped least squares: M hand targets from M seeds at once.

    Joints are clipped to the limits (``limit_margin`` inside them) after every step. Rows stop
    iterating once within tolerance or once they stall (module docstring).

    Args:
        arm: the kinematic model.
        targets: (M, 4, 4) float64 hand poses, base frame [m].
        seeds: (M, 7) float64 start configurations [rad].
        config: damping and tolerances (``max_iterations`` unless given).
        max_iterations: iteration cap of this call (a warm start needs only a few).
        limit_margin: solutions stay this far inside the position limits [rad], >= 0.
    """
    lower = np.array(arm.limits.lower) + limit_margin
    upper = np.array(arm.limits.upper) - limit_margin
    if not (limit_margin >= 0.0 and np.all(lower < upper)):
        raise ValueError(f"limit_margin must be >= 0 and leave a range, got {limit_margin}")
    q = np.clip(np.asarray(seeds, dtype=np.float64).reshape(-1, NUM_JOINTS), lower, upper)
    targets = np.asarray(targets, dtype=np.float64).reshape(-1, 4, 4)
    if len(targets) != len(q):
        raise ValueError(f"{len(targets)} targets but {len(q)} seeds")
    iterations = config.max_iterations if max_iterations is None else max_iterations
    damping = config.damping**2 * np.eye(6)
    active = np.arange(len(q))
    position_error = np.full(len(q), np.inf)
    orientation_error = np.full(len(q), np.inf)
    window = config.stall_iterations
    # Each row's smallest error so far, per iteration; kept only where the stall rule is on.
    lowest = np.full((iterations + 1, len(q)) if window else (0, 0), np.inf)
    steps = np.zeros(len(q), dtype=np.int64)
    for iteration in range(iterations + 1):
        hand, jacobian = arm.hand_jacobians(q[active])
        goal = targets[active]
        error = np.concatenate([goal[:, :3, 3] - hand[:, :3, 3],
                                _rotation_vectors(goal[:, :3, :3]
                                                  @ hand[:, :3, :3].transpose(0, 2, 1))], axis=1)
        position_error[active] = np.linalg.norm(error[:, :3], axis=1)
        orientation_error[active] = np.linalg.norm(error[:, 3:], axis=1)
        done = ((position_error[active] <= config.position_tolerance)
                & (orientation_error[active] <= config.orientation_tolerance))
        keep = ~done
        if window:
            error_sum = position_error[active] + orientation_error[active]
            lowest[iteration, active] = (np.minimum(error_sum, lowest[iteration - 1, active])
                                         if iteration else error_sum)
            if iteration >= window:
                keep &= lowest[iteration, active] <= ((1.0 - config.stall_gain)
                                                      * lowest[iteration - window, active])
        active, jacobian, error = active[keep], jacobian[keep], error[keep]
        if not len(active) or iteration == iterations:
            break
        gram = jacobian @ jacobian.transpose(0, 2, 1) + damping
        step = (jacobian.transpose(0, 2, 1) @ np.linalg.solve(gram, error[:, :, None]))[:, :, 0]
        q[active] = np.clip(q[active] + step, lower, upper)
        steps[active] += 1
    success = ((position_error <= config.position_tolerance)
               & (orientation_error <= config.orientation_tolerance))
    return BatchIKResult(success, q, position_error, orientation_error, steps)


def solve_hand_ik_seeded(arm: FrankaArm, targets: np.ndarray, config: IKConfig,
                         limit_margin: float = 0.0) -> BatchIKResult:
    """M hand targets from the seeds of :func:`ik_seeds` in turn, each seed batched over the
    rows the ones before did not solve.

    Args:
        targets: (M, 4, 4) float64 hand poses, base frame [m].
        config, limit_margin: as in :func:`solve_hand_ik_batch`.

    Returns:
        Per row the first seed's solution, else the last seed's iterate; ``iterations`` summed
        over the seeds tried.
    """
    targets = np.asarray(targets, dtype=np.float64).reshape(-1, 4, 4)
    seeds = (np.stack([ik_seeds(arm, target) for target in targets]) if len(targets)
             else np.zeros((0, 3, NUM_JOINTS)))
    result = solve_hand_ik_batch(arm, targets, seeds[:, 0], config, limit_margin=limit_margin)
    for s in range(1, seeds.shape[1]):
        rows = np.flatnonzero(~result.success)
        if len(rows) == 0:
            break
        retry = solve_hand_ik_batch(arm, targets[rows], seeds[rows, s], config,
                                    limit_margin=limit_margin)
        for name in ("success", "q", "position_error", "orientation_error"):
            getattr(result, name)[rows] = getattr(retry, name)
        result.iterations[rows] += retry.iterations
    return result
