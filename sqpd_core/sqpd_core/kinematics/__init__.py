"""Robot kinematics: the Franka arms (Panda, FR3) as pinocchio models built from their DH table."""

from sqpd_core.kinematics.franka import (
    ARM_IDS,
    FRANKA_LIMITS,
    NUM_JOINTS,
    FrankaArm,
    JointLimits,
    arm_model,
)

__all__ = ["ARM_IDS", "FRANKA_LIMITS", "NUM_JOINTS", "FrankaArm", "JointLimits", "arm_model"]
