"""Pose decomposition ``T = C U`` of SQPD-Net (appendix B.1), with a configurable table height.

An object pose ``T = [[R, t], [0, 1]]`` in the base frame (z up) is split into

* ``C``, the *planar frame*: ``[[Rot(z, theta), (t_x, t_y, table_z)], [0, 1]]``, a frame lying
  on the table plane ``z = table_z`` under the object origin, and
* ``U = C^-1 T``, the remaining rigid transform: ``[[R_U, (0, 0, t_z - table_z)], [0, 1]]``,
  whose translation is the object's height above the table top and whose rotation ``R_U`` is
  a pure *swing*: a rotation by the tilt angle ``phi`` about an axis in the xy plane of ``C``
  (its rotation vector has zero z component).

Construction (paper notation, ``z`` = object z axis in the base frame, ``z0 = (0, 0, 1)``):
``cos phi = z . z0``, ``sin phi = |z x z0|``, ``w = (z x z0) / |z x z0|``; ``M1`` rotates the
frame ``T`` by ``phi`` about ``R^-1 w`` (the axis expressed in the object frame), so the z axis
of ``T M1`` is world-up; ``M2`` is the pure translation along that z axis by
``table_z - t_z``; ``C = T M1 M2`` and ``U = (M1 M2)^-1``.

Differences from the paper and its reference code (project conventions):

* ``table_z`` (m, base frame) is a parameter, default 0. ``C`` sits *on* the table plane, so
  its translation is ``(t_x, t_y, table_z)`` rather than ``(t_x, t_y, 0)``, and ``U``'s
  z-translation is the height above the table top. Property (iii) of the paper still holds
  exactly: for ``C_a`` of the planar form (3) (rotation about z plus an xy translation, **no**
  z shift) the decomposition of ``C_a T`` is ``(C_a C, U)``; ``C_a C`` is again at
  ``z = table_z`` because ``C_a`` neither tilts nor lifts.
* The rotation of ``C`` is rebuilt as ``Rot(z, theta)`` from its yaw, so ``C`` is exactly
  planar (exact zeros/one in row and column 2) even when ``M1`` carries rounding errors.
  ``U`` is then computed as ``C^-1 T``, so ``C @ U`` reproduces ``T`` to rounding.
* Degenerate tilts. ``phi = 0`` (object z exactly up): ``M1 = I``. ``phi = pi`` (object z
  exactly down, i.e. ``R[0, 2] == R[1, 2] == 0``): the axis ``w`` is undefined; we rotate by
  ``pi`` about the object's own x axis (``R^-1 w := (1, 0, 0)``), giving
  ``R_C = R diag(1, -1, -1) = [x, -y, -z]``, a proper rotation about world z whose yaw is the
  heading of the object x axis. The choice depends on the body frame only, so it commutes
  with ``C_a`` and property (iii) holds there too. It is the limit of tilts about the body x
  axis; the decomposition is intrinsically discontinuous at ``phi = pi`` (approaching the flip
  by tilting about another body axis gives another yaw), and near ``phi = pi`` the yaw of ``C``
  is ill-conditioned (sensitivity ~ 1 / sin phi), which no convention can avoid.
* Near-degenerate tilts (``sin phi`` tiny but non-zero) use the genuine axis: the rotation
  vector ``phi w`` is evaluated as ``(z_y, -z_x, 0) * phi / sin phi`` (``phi / sin phi -> 1``),
  with ``sin phi = hypot(z_x, z_y)`` computed without cancellation, so results are finite and
  continuous as ``phi -> 0``.

The paper's reference code used ``R_C = -R[:, [1, 0, 2]]`` for upside-down objects; that is a
proper rotation too (a half-turn about the body axis ``(x - y) / sqrt 2``), just a different
convention: it equals our ``R_C @ Rot(z, pi / 2)``, i.e. its yaw of an exactly flipped object is
ours plus ``pi / 2``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from sqpd_core.geometry.transforms import (
    FloatArray,
    _as_array,
    _as_rigid_pose,
    is_planar_pose,
    rot_z,
    se2_pose,
    so3_exp,
    yaw_of,
)

__all__ = [
    "decompose_pose",
    "planar_frame",
    "planar_pose_from_state",
    "planar_state",
    "tilt_angle",
]


def tilt_angle(R: ArrayLike) -> FloatArray:
    """Tilt ``phi`` between the object z axis and the base z axis (the angle of ``M1``).

    Args:
        R: (..., 3, 3) float64 rotation matrices, object orientation in the base frame.

    Returns:
        (...) float64 tilt (rad) in [0, pi]: ``atan2(|z x z0|, z . z0)``.
    """
    R = _as_array(R, (3, 3), "R")
    return np.arctan2(np.hypot(R[..., 0, 2], R[..., 1, 2]), R[..., 2, 2])


def _alignment_rotvec(R: FloatArray) -> FloatArray:
    """Rotation vector ``phi * R^-1 w`` of ``M1``, expressed in the object frame, (..., 3)."""
    zx, zy, zz = R[..., 0, 2], R[..., 1, 2], R[..., 2, 2]
    sin_phi = np.hypot(zx, zy)
    phi = np.arctan2(sin_phi, zz)
    tilted = sin_phi > 0.0
    scale = np.divide(phi, sin_phi, out=np.ones_like(phi), where=tilted)
    # phi * w in the base frame, with z x z0 = (z_y, -z_x, 0) exactly.
    rotvec_base = np.stack([zy * scale, -zx * scale, np.zeros_like(scale)], axis=-1)
    rotvec_body = np.einsum("...ji,...j->...i", R, rotvec_base)
    upside_down = ~tilted & (zz < 0.0)
    return np.where(upside_down[..., None], np.array([np.pi, 0.0, 0.0]), rotvec_body)


def _planar_yaw(R: FloatArray) -> FloatArray:
    """Yaw (rad) of ``R M1``, whose z axis is world-up by construction, (...)."""
    x_axis = np.einsum("...ij,...j->...i", R, so3_exp(_alignment_rotvec(R))[..., :, 0])
    return np.arctan2(x_axis[..., 1], x_axis[..., 0])


def _planar_frame(T: FloatArray, table_z: FloatArray) -> FloatArray:
    """``C`` for validated poses and table heights (broadcast), (..., 4, 4)."""
    batch = np.broadcast_shapes(T.shape[:-2], table_z.shape)
    C = np.zeros((*batch, 4, 4))
    C[..., :3, :3] = rot_z(_planar_yaw(T[..., :3, :3]))
    C[..., 0, 3] = T[..., 0, 3]
    C[..., 1, 3] = T[..., 1, 3]
    C[..., 2, 3] = table_z
    C[..., 3, 3] = 1.0
    return C


def planar_frame(T: ArrayLike, table_z: ArrayLike = 0.0) -> FloatArray:
    """Planar frame ``C`` of ``T = C U`` (see the module docstring for the conventions).

    Args:
        T: (..., 4, 4) float64 rigid transforms (checked to 1e-6), object pose in the base
            frame.
        table_z: (...) float64, height of the table top in the base frame (m); scalar or
            broadcastable to the batch dims of ``T``. Default 0.

    Returns:
        (..., 4, 4) float64 ``C = [[Rot(z, theta), (t_x, t_y, table_z)], [0, 1]]`` in the base
        frame, exactly planar.
    """
    T = _as_rigid_pose(T)
    return _planar_frame(T, _as_array(table_z, (), "table_z"))


def decompose_pose(T: ArrayLike, table_z: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray]:
    """Decompose object poses as ``T = C @ U`` (SQPD-Net appendix B.1, table at ``table_z``).

    Args:
        T: (..., 4, 4) float64 rigid transforms (checked to 1e-6), object pose in the base
            frame.
        table_z: (...) float64, height of the table top in the base frame (m); scalar or
            broadcastable to the batch dims of ``T``. Default 0.

    Returns:
        C: (..., 4, 4) float64 planar frame in the base frame,
            ``[[Rot(z, theta), (t_x, t_y, table_z)], [0, 1]]`` (exactly planar).
        U: (..., 4, 4) float64 object pose in the frame ``C``,
            ``[[R_U, (0, 0, t_z - table_z)], [0, 1]]`` with ``R_U`` a rotation by the tilt
            angle about an axis in the xy plane of ``C``.
        ``C @ U`` equals ``T`` to rounding.
    """
    T = _as_rigid_pose(T)
    table_z = _as_array(table_z, (), "table_z")
    C = _planar_frame(T, table_z)
    U = np.zeros_like(C)
    U[..., :3, :3] = np.swapaxes(C[..., :3, :3], -1, -2) @ T[..., :3, :3]
    U[..., 2, 3] = T[..., 2, 3] - table_z
    U[..., 3, 3] = 1.0
    return C, U


def planar_state(C: ArrayLike) -> FloatArray:
    """Planar state ``(x, y, theta)`` of planar frames.

    Args:
        C: (..., 4, 4) float64 planar poses in the base frame (rotation about z only, at any
            height; checked to 1e-6), e.g. from :func:`planar_frame`.

    Returns:
        (..., 3) float64 ``[x (m), y (m), theta (rad, in (-pi, pi])]`` in the base frame.
    """
    C = _as_array(C, (4, 4), "C")
    if not np.all(is_planar_pose(C, atol=1e-6, z=None)):
        raise ValueError("C: expected planar poses [[Rot(z, theta), (x, y, z)], [0, 1]]")
    return np.stack([C[..., 0, 3], C[..., 1, 3], yaw_of(C[..., :3, :3])], axis=-1)


def planar_pose_from_state(state: ArrayLike, table_z: ArrayLike = 0.0) -> FloatArray:
    """Planar frame from ``(x, y, theta)``; inverse of :func:`planar_state`.

    Args:
        state: (..., 3) float64 ``[x (m), y (m), theta (rad)]`` in the base frame.
        table_z: (...) float64, height of the frame (the table top) in the base frame (m);
            broadcastable to the batch dims of ``state``. Default 0.

    Returns:
        (..., 4, 4) float64 ``[[Rot(z, theta), (x, y, table_z)], [0, 1]]`` in the base frame.
    """
    state = _as_array(state, (3,), "state")
    table_z = _as_array(table_z, (), "table_z")
    C = se2_pose(state[..., 0], state[..., 1], state[..., 2])
    C = np.broadcast_to(C, (*np.broadcast_shapes(C.shape[:-2], table_z.shape), 4, 4)).copy()
    C[..., 2, 3] = table_z
    return C
