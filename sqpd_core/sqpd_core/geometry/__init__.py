"""Rigid-body geometry: SE(3)/SE(2) helpers and the SQPD-Net pose decomposition ``T = C U``.

Quaternions are ``(x, y, z, w)``; poses are ``(..., 4, 4)`` float64 matrices in SI units, the
world frame being the robot base frame (z up). See :mod:`.transforms` and
:mod:`.decomposition` for the conventions.
"""

from sqpd_core.geometry.decomposition import (
    decompose_pose,
    planar_frame,
    planar_pose_from_state,
    planar_state,
    tilt_angle,
)
from sqpd_core.geometry.transforms import (
    invert_pose,
    is_planar_pose,
    make_pose,
    matrix_to_quat,
    pose_from_pos_quat,
    pose_to_pos_quat,
    quat_normalize,
    quat_to_matrix,
    received_pose,
    rot_z,
    se2_pose,
    skew,
    so3_exp,
    transform_points,
    wrap_angle,
    yaw_of,
)

__all__ = [
    "decompose_pose",
    "invert_pose",
    "is_planar_pose",
    "make_pose",
    "matrix_to_quat",
    "planar_frame",
    "planar_pose_from_state",
    "planar_state",
    "pose_from_pos_quat",
    "pose_to_pos_quat",
    "received_pose",
    "quat_normalize",
    "quat_to_matrix",
    "rot_z",
    "se2_pose",
    "skew",
    "so3_exp",
    "tilt_angle",
    "transform_points",
    "wrap_angle",
    "yaw_of",
]
