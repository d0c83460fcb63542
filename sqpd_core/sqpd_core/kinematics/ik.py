"""Inverse kinematics of the Franka hand: damped least squares on the pinocchio model.

The error is the SE(3) logarithm of the hand's pose relative to the target (hand frame), the step
``dq = J^T (J J^T + damping^2 I)^-1 e`` with the Jacobian of that logarithm; joints are clipped to
the arm's position limits after every step, so a returned solution is always within them.

With ``stall_iterations`` set, a seed whose error (position [m] plus orientation [rad]) has not
fallen below ``1 - stall_gain`` times its best of ``stall_iterations`` iterations before is
given up: out of reach or pinned at a joint limit, it would spend the whole ``max_iterations``
without converging. It is off by default and on in the grasp checks
(:class:`~sqpd_core.planning.grasp.GraspConfig`), where most IK time went into candidates out
of reach. Measured with 30 iterations and 1 % against the plain cap, on hand poses of random
configurations over the whole joint range (the three seeds of :func:`ik_seeds`): seed 3, 200
poses: 186 of the 187 solved stay solved (panda; fr3 181 of 181) with 2.2 times fewer
iterations; seed 5, 150 poses: 141 of 142; one seed in the batch solver, seed 3: 142 of 145
(fr3 151 of 153).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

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


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`solve_hand_ik`.

    Attributes:
        success: the tolerances are met (and the joints are within limits, always).
        q: (7,) float64 joints [rad], the best found.
        position_error: [m]. orientation_error: [rad].
        iterations: Jacobian steps taken, over all seeds tried.
    """

    success: bool
    q: np.ndarray
    position_error: float
    orientation_error: float
    iterations: int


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


def solve_hand_ik(arm: FrankaArm, target: np.ndarray, seeds: np.ndarray,
                  config: IKConfig) -> IKResult:
    """Joints that put ``<arm_id>_hand`` at ``target``, tried from each seed in turn.

    Args:
        arm: the kinematic model (its joint limits bound every iterate).
        target: (4, 4) float64 hand pose, base frame [m].
        seeds: (S, 7) float64 start configurations [rad].
        config: iteration count, damping and tolerances.

    Returns:
        The first solution within tolerance, else the best (smallest error) iterate found.
        A seed stops at a solution, at ``max_iterations`` or when it stalls (module docstring).
    """
    model = arm.model
    data = model.createData()
    frame = model.getFrameId(arm.hand_frame)
    goal = pin.SE3(np.asarray(target[:3, :3], dtype=np.float64),
                   np.asarray(target[:3, 3], dtype=np.float64))
    lower, upper = np.array(arm.limits.lower), np.array(arm.limits.upper)
    damping = config.damping**2 * np.eye(6)
    best: IKResult | None = None
    window = config.stall_iterations
    steps = 0
    for seed in np.asarray(seeds, dtype=np.float64).reshape(-1, NUM_JOINTS):
        q = np.clip(seed, lower, upper)
        lowest: list[float] = []  # this seed's smallest error up to each iteration
        for iteration in range(config.max_iterations + 1):
            pin.framesForwardKinematics(model, data, q)
            relative = data.oMf[frame].actInv(goal)
            error = pin.log6(relative).vector  # (linear, angular), hand frame
            position_error = float(np.linalg.norm(relative.translation))
            orientation_error = float(np.linalg.norm(error[3:]))
            ok = (position_error <= config.position_tolerance
                  and orientation_error <= config.orientation_tolerance)
            if best is None or position_error + orientation_error < (best.position_error
                                                                     + best.orientation_error):
                best = IKResult(ok, q.copy(), position_error, orientation_error, steps)
            if ok:
                return replace(best, iterations=steps)
            error_sum = position_error + orientation_error
            lowest.append(min(error_sum, lowest[-1]) if lowest else error_sum)
            if iteration == config.max_iterations or (
                    window and iteration >= window
                    and lowest[-1] > (1.0 - config.stall_gain) * lowest[-1 - window]):
                break
            jacobian = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL)
            jacobian = pin.Jlog6(relative.inverse()) @ jacobian
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + damping, error)
            q = np.clip(q + step, lower, upper)
            steps += 1
    if best is None:
        raise ValueError("seeds must hold at least one (7,) configuration")
    return replace(best, iterations=steps)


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

    The same step as :func:`solve_hand_ik` with the error and the Jacobian in the base frame
    (hand position error, rotation vector of ``R_target R^T``); joints are clipped to the
    limits (``limit_margin`` inside them) after every step. Rows stop iterating once within
    tolerance or once they stall (module docstring).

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
    lowest = np.full((iterations + 1, len(q)), np.inf)  # each row's smallest error so far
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
        error_sum = position_error[active] + orientation_error[active]
        lowest[iteration, active] = (np.minimum(error_sum, lowest[iteration - 1, active])
                                     if iteration else error_sum)
        keep = ~done
        if window and iteration >= window:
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
