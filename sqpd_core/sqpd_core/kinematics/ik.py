"""Inverse kinematics of the Franka hand: damped least squares on the pinocchio model.

The error is the SE(3) logarithm of the hand's pose relative to the target (hand frame), the step
``dq = J^T (J J^T + damping^2 I)^-1 e`` with the Jacobian of that logarithm; joints are clipped to
the arm's position limits after every step, so a returned solution is always within them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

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

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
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
    """

    success: bool
    q: np.ndarray
    position_error: float
    orientation_error: float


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
    """
    model = arm.model
    data = model.createData()
    frame = model.getFrameId(arm.hand_frame)
    goal = pin.SE3(np.asarray(target[:3, :3], dtype=np.float64),
                   np.asarray(target[:3, 3], dtype=np.float64))
    lower, upper = np.array(arm.limits.lower), np.array(arm.limits.upper)
    damping = config.damping**2 * np.eye(6)
    best: IKResult | None = None
    for seed in np.asarray(seeds, dtype=np.float64).reshape(-1, NUM_JOINTS):
        q = np.clip(seed, lower, upper)
        for _ in range(config.max_iterations + 1):
            pin.framesForwardKinematics(model, data, q)
            relative = data.oMf[frame].actInv(goal)
            error = pin.log6(relative).vector  # (linear, angular), hand frame
            position_error = float(np.linalg.norm(relative.translation))
            orientation_error = float(np.linalg.norm(error[3:]))
            ok = (position_error <= config.position_tolerance
                  and orientation_error <= config.orientation_tolerance)
            if best is None or position_error + orientation_error < (best.position_error
                                                                     + best.orientation_error):
                best = IKResult(ok, q.copy(), position_error, orientation_error)
            if ok:
                return best
            jacobian = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL)
            jacobian = pin.Jlog6(relative.inverse()) @ jacobian
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + damping, error)
            q = np.clip(q + step, lower, upper)
    if best is None:
        raise ValueError("seeds must hold at least one (7,) configuration")
    return best
