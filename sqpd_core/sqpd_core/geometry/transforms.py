"""Rotation, SE(3) and planar SE(2) helpers, vectorised over leading batch dimensions.

Conventions used throughout ``sqpd_core``:

* SI units: metres for translations, radians for angles.
* The world frame is the robot base frame, z up.
* Quaternions are ``(x, y, z, w)`` (scalar last), as in ROS and ``scipy.spatial.transform``.
* Poses are homogeneous ``(..., 4, 4)`` matrices ``[[R, t], [0, 1]]``; a pose ``T`` of an
  object "in the base frame" maps object-frame coordinates to base-frame coordinates.
* Every function accepts arbitrary leading batch dimensions ``...`` (broadcast where several
  arrays are given) and returns ``float64`` arrays; inputs are converted to ``float64``.

Inputs are validated at every public entry point: a wrong trailing shape or a non-finite
entry raises :class:`ValueError`. Functions documented as taking a rotation (or a rigid
pose) additionally reject matrices that are not orthonormal with determinant +1 (and, for
poses, whose last row is not ``[0, 0, 0, 1]``) within ``1e-6``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "invert_pose",
    "is_planar_pose",
    "make_pose",
    "matrix_to_quat",
    "pose_from_pos_quat",
    "pose_to_pos_quat",
    "quat_normalize",
    "quat_to_matrix",
    "rot_z",
    "se2_pose",
    "skew",
    "so3_exp",
    "wrap_angle",
    "yaw_of",
]

FloatArray = NDArray[np.float64]


def _as_array(x: ArrayLike, tail: tuple[int, ...], name: str) -> FloatArray:
    """Convert ``x`` to float64 and check its trailing shape ``tail`` and finiteness."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim < len(tail) or a.shape[a.ndim - len(tail) :] != tail:
        dims = "".join(f",{d}" for d in tail)
        raise ValueError(f"{name}: expected (...{dims}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected finite values, got NaN or inf entries")
    return a


def _check_rotation(R: FloatArray, name: str, atol: float = 1e-6) -> None:
    """Raise ValueError unless every ``R[..., :, :]`` is orthonormal with det +1."""
    gram_err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3))
    # det R as the triple product of the rows (several times faster than an LU per matrix).
    det = np.einsum("...i,...i->...", np.cross(R[..., 0, :], R[..., 1, :]), R[..., 2, :])
    if R.size and (np.max(gram_err) > atol or np.min(det) <= 0.0):
        raise ValueError(
            f"{name}: expected proper rotation matrices (R^T R = I, det R = +1 within {atol})"
        )


def _as_rotation(R: ArrayLike, name: str = "R") -> FloatArray:
    """Validated ``(..., 3, 3)`` float64 rotation matrices."""
    R = _as_array(R, (3, 3), name)
    _check_rotation(R, name)
    return R


def _as_rigid_pose(T: ArrayLike, name: str = "T", atol: float = 1e-6) -> FloatArray:
    """Validated ``(..., 4, 4)`` float64 rigid transforms (rotation block + last row checked)."""
    T = _as_array(T, (4, 4), name)
    _check_rotation(T[..., :3, :3], name, atol)
    if T.size and np.max(np.abs(T[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0]))) > atol:
        raise ValueError(f"{name}: expected last row [0, 0, 0, 1] within {atol}")
    return T


def skew(w: ArrayLike) -> FloatArray:
    """Skew-symmetric cross-product matrix, ``skew(w) @ v == cross(w, v)``.

    Args:
        w: (..., 3) float64, any 3-vector (e.g. an angular velocity in rad/s or a rotation
            vector in rad); frame-agnostic.

    Returns:
        (..., 3, 3) float64 skew-symmetric matrices ``[w]_x`` in the same frame as ``w``.
    """
    w = _as_array(w, (3,), "w")
    S = np.zeros((*w.shape[:-1], 3, 3))
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    S[..., 0, 1], S[..., 0, 2] = -z, y
    S[..., 1, 0], S[..., 1, 2] = z, -x
    S[..., 2, 0], S[..., 2, 1] = -y, x
    return S


def so3_exp(rotvec: ArrayLike) -> FloatArray:
    """Rotation matrix of a rotation vector (Rodrigues' formula, exponential map of so(3)).

    ``R = I + sin(a)/a [r] + (1 - cos(a))/a^2 [r]^2`` with ``a = |r|``. Both coefficients are
    evaluated through ``sinc`` (the second as ``0.5 * sinc(a / 2)^2``), so there is no
    division by zero at ``a = 0`` and no cancellation in ``1 - cos(a)`` for tiny angles.

    Args:
        rotvec: (..., 3) float64, rotation vector ``r = angle * unit_axis`` (rad); any angle,
            including 0 and >= pi. The axis is expressed in the frame the rotation acts in.

    Returns:
        (..., 3, 3) float64 proper rotation matrices ``exp([r]_x)``.
    """
    r = _as_array(rotvec, (3,), "rotvec")
    angle = np.linalg.norm(r, axis=-1)
    a = np.sinc(angle / np.pi)  # sin(angle) / angle
    b = 0.5 * np.sinc(angle / (2.0 * np.pi)) ** 2  # (1 - cos(angle)) / angle^2
    K = skew(r)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def quat_normalize(q: ArrayLike) -> FloatArray:
    """Scale quaternions to unit norm (the sign is kept).

    Args:
        q: (..., 4) float64 quaternions ``(x, y, z, w)``, non-zero norm.

    Returns:
        (..., 4) float64 unit quaternions ``(x, y, z, w)``.

    Raises:
        ValueError: wrong shape, non-finite entries or a (near-)zero quaternion.
    """
    q = _as_array(q, (4,), "q")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if q.size and np.min(norm) < 1e-12:
        raise ValueError("q: expected non-zero quaternions, got a norm < 1e-12")
    return q / norm


def quat_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrices of quaternions (normalised first, so any non-zero scale is accepted).

    Args:
        q: (..., 4) float64 quaternions ``(x, y, z, w)``; ``q`` and ``-q`` give the same matrix.

    Returns:
        (..., 3, 3) float64 proper rotation matrices, acting in the same frame as ``q``.
    """
    q = quat_normalize(q)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[..., 0, 1] = 2.0 * (x * y - z * w)
    R[..., 0, 2] = 2.0 * (x * z + y * w)
    R[..., 1, 0] = 2.0 * (x * y + z * w)
    R[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[..., 1, 2] = 2.0 * (y * z - x * w)
    R[..., 2, 0] = 2.0 * (x * z - y * w)
    R[..., 2, 1] = 2.0 * (y * z + x * w)
    R[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


def matrix_to_quat(R: ArrayLike) -> FloatArray:
    """Unit quaternions of rotation matrices, in canonical sign.

    Uses Shepperd's method (the largest of ``w^2, x^2, y^2, z^2`` is recovered from the
    diagonal, the others from off-diagonal sums/differences), which is accurate for every
    rotation including half-turns.

    Canonical sign: ``w >= 0``; for half-turns (``w == 0``) the first non-zero component of
    ``(x, y, z)`` is positive. This is the same rule as scipy's ``as_quat(canonical=True)``.

    Args:
        R: (..., 3, 3) float64 proper rotation matrices (checked to 1e-6).

    Returns:
        (..., 4) float64 unit quaternions ``(x, y, z, w)``.
    """
    R = _as_rotation(R)
    trace = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    candidates = np.empty((*R.shape[:-2], 4, 4))  # [..., case, component]
    for i in range(3):  # case i: the x/y/z component with index i is the largest
        j, k = (i + 1) % 3, (i + 2) % 3
        candidates[..., i, i] = 1.0 - trace + 2.0 * R[..., i, i]
        candidates[..., i, j] = R[..., j, i] + R[..., i, j]
        candidates[..., i, k] = R[..., k, i] + R[..., i, k]
        candidates[..., i, 3] = R[..., k, j] - R[..., j, k]
    candidates[..., 3, 0] = R[..., 2, 1] - R[..., 1, 2]
    candidates[..., 3, 1] = R[..., 0, 2] - R[..., 2, 0]
    candidates[..., 3, 2] = R[..., 1, 0] - R[..., 0, 1]
    candidates[..., 3, 3] = 1.0 + trace
    diag = np.stack([R[..., 0, 0], R[..., 1, 1], R[..., 2, 2], trace], axis=-1)
    case = np.argmax(diag, axis=-1)[..., None, None]
    q = np.take_along_axis(candidates, case, axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    ordered = q[..., [3, 0, 1, 2]]
    lead = np.argmax(ordered != 0.0, axis=-1)[..., None]
    sign = np.where(np.take_along_axis(ordered, lead, axis=-1) < 0.0, -1.0, 1.0)
    return q * sign


def make_pose(R: ArrayLike, t: ArrayLike) -> FloatArray:
    """Homogeneous pose ``[[R, t], [0, 1]]``; batch dims of ``R`` and ``t`` broadcast.

    Args:
        R: (..., 3, 3) float64 proper rotation matrices (checked to 1e-6), orientation of the
            child frame in the parent frame (e.g. the object in the base frame).
        t: (..., 3) float64, position of the child origin in the parent frame (m).

    Returns:
        (..., 4, 4) float64 rigid transforms child -> parent.
    """
    R = _as_rotation(R)
    t = _as_array(t, (3,), "t")
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros((*batch, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def pose_from_pos_quat(pos: ArrayLike, quat: ArrayLike) -> FloatArray:
    """Pose from a position and a quaternion (ROS ``geometry_msgs/Pose`` layout).

    Args:
        pos: (..., 3) float64, position of the child origin in the parent frame (m).
        quat: (..., 4) float64, orientation ``(x, y, z, w)`` of the child in the parent
            frame; normalised here. Batch dims broadcast with ``pos``.

    Returns:
        (..., 4, 4) float64 rigid transforms child -> parent.
    """
    return make_pose(quat_to_matrix(quat), pos)


def received_pose(pos: ArrayLike, quat: ArrayLike) -> FloatArray:
    """The pose a receiver rebuilds from a ``geometry_msgs/Pose``'s position and quaternion
    (as :func:`pose_from_pos_quat`, the quaternion divided by its norm first).

    The one conversion push_executor applies to a grasp goal and the grasp check applies to
    the pose it will send (``received_pose(*pose_to_pos_quat(T))``): both then plan bit for bit
    the same pose. The round trip moves a rotation that is orthonormal to ~1e-8 (object poses
    from a physics engine) by ~4e-9, and the executor's IK chain can take another branch on
    that: 5 of the 125 executable grasps of 30 random scenes had no executed motion after it.

    Args:
        pos: (..., 3) float64 position [m]. quat: (..., 4) float64 ``(x, y, z, w)``, nonzero.

    Returns:
        (..., 4, 4) float64 rigid transforms.
    """
    q = np.asarray(quat, dtype=np.float64)
    return pose_from_pos_quat(pos, q / np.linalg.norm(q, axis=-1, keepdims=True))


def pose_to_pos_quat(T: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Split a pose into position and canonical quaternion (inverse of pose_from_pos_quat).

    Args:
        T: (..., 4, 4) float64 rigid transforms child -> parent (checked to 1e-6).

    Returns:
        pos: (..., 3) float64, child origin in the parent frame (m).
        quat: (..., 4) float64 unit quaternion ``(x, y, z, w)``, canonical sign as in
            :func:`matrix_to_quat`.
    """
    T = _as_rigid_pose(T)
    return T[..., :3, 3].copy(), matrix_to_quat(T[..., :3, :3])


def invert_pose(T: ArrayLike) -> FloatArray:
    """Closed-form inverse of rigid transforms: ``[[R^T, -R^T t], [0, 1]]``.

    Args:
        T: (..., 4, 4) float64 rigid transforms child -> parent (checked to 1e-6).

    Returns:
        (..., 4, 4) float64 rigid transforms parent -> child.
    """
    T = _as_rigid_pose(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    Tinv = np.zeros_like(T)
    Tinv[..., :3, :3] = Rt
    Tinv[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    Tinv[..., 3, 3] = 1.0
    return Tinv


def rot_z(theta: ArrayLike) -> FloatArray:
    """Rotation about the z axis by ``theta`` (right-handed, counter-clockwise seen from +z).

    Args:
        theta: (...) float64 angle (rad).

    Returns:
        (..., 3, 3) float64 ``[[c, -s, 0], [s, c, 0], [0, 0, 1]]`` with exact zeros and one.
    """
    theta = _as_array(theta, (), "theta")
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros((*theta.shape, 3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R


def se2_pose(x: ArrayLike, y: ArrayLike, theta: ArrayLike) -> FloatArray:
    """Planar pose as an SE(3) element ``[[Rot(z, theta), (x, y, 0)], [0, 1]]``.

    This is the form of eq. (3) of the SQPD-Net paper (rotation about the base z axis plus a
    translation in the base xy plane, no height).

    Args:
        x: (...) float64, x position in the base frame (m).
        y: (...) float64, y position in the base frame (m).
        theta: (...) float64, yaw about the base z axis (rad). ``x, y, theta`` broadcast.

    Returns:
        (..., 4, 4) float64 planar rigid transforms.
    """
    x = _as_array(x, (), "x")
    y = _as_array(y, (), "y")
    theta = _as_array(theta, (), "theta")
    batch = np.broadcast_shapes(x.shape, y.shape, theta.shape)
    T = np.zeros((*batch, 4, 4))
    T[..., :3, :3] = rot_z(theta)
    T[..., 0, 3] = x
    T[..., 1, 3] = y
    T[..., 3, 3] = 1.0
    return T


def yaw_of(R: ArrayLike) -> FloatArray:
    """Yaw ``atan2(R[1, 0], R[0, 0])``: heading of the rotated x axis in the base xy plane.

    Exact inverse of :func:`rot_z` (modulo 2 pi). For a tilted rotation this is the heading
    of the body x axis, which is *not* the yaw of the planar frame of
    :func:`sqpd_core.geometry.decomposition.planar_frame`.

    Args:
        R: (..., 3, 3) float64 rotation matrices, orientation in the base frame.

    Returns:
        (...) float64 yaw (rad) in (-pi, pi].
    """
    R = _as_array(R, (3, 3), "R")
    return wrap_angle(np.arctan2(R[..., 1, 0], R[..., 0, 0]))


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angles to the half-open interval (-pi, pi] (pi stays pi, -pi becomes pi).

    Args:
        a: (...) float64 angles (rad).

    Returns:
        (...) float64 angles (rad) in (-pi, pi], equal to ``a`` modulo 2 pi; angles already
        in (-pi, pi] are returned unchanged (bit for bit).
    """
    a = _as_array(a, (), "a")
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    wrapped = np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)
    return np.where((a > -np.pi) & (a <= np.pi), a, wrapped)


def is_planar_pose(T: ArrayLike, atol: float = 1e-9, z: float | None = 0.0) -> NDArray[np.bool_]:
    """Whether poses have the planar form ``[[Rot(z, theta), (x, y, z)], [0, 1]]`` (eq. (3)).

    Checks, each to ``atol``: rotation row 2 and column 2 equal ``(0, 0, 1)``; the top-left
    2x2 block is orthonormal with det +1; the last row is ``[0, 0, 0, 1]``; and, unless ``z``
    is None, the translation height equals ``z`` (eq. (3) proper is ``z = 0``; the planar
    frames of :mod:`sqpd_core.geometry.decomposition` sit at ``z = table_z``). Non-finite
    poses are reported as not planar.

    Args:
        T: (..., 4, 4) float64 poses in the base frame.
        atol: absolute tolerance (unitless for rotation entries, m for the height).
        z: required translation height in the base frame (m), or None to accept any height.

    Returns:
        (...) bool, True where ``T`` is planar.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ValueError(f"T: expected (...,4,4), got {T.shape}")
    e3 = np.array([0.0, 0.0, 1.0])
    R2 = T[..., :2, :2]
    gram = np.swapaxes(R2, -1, -2) @ R2
    det = R2[..., 0, 0] * R2[..., 1, 1] - R2[..., 0, 1] * R2[..., 1, 0]
    ok = np.all(np.abs(T[..., 2, :3] - e3) <= atol, axis=-1)
    ok &= np.all(np.abs(T[..., :3, 2] - e3) <= atol, axis=-1)
    ok &= np.all(np.abs(gram - np.eye(2)) <= atol, axis=(-2, -1))
    ok &= np.abs(det - 1.0) <= atol
    ok &= np.all(np.abs(T[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])) <= atol, axis=-1)
    if z is not None:
        ok &= np.abs(T[..., 2, 3] - z) <= atol
    return ok


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points by a rigid transform: ``R p + t`` for every point (NaN propagates).

    Args:
        T: (4, 4) pose, target <- source frame [m].
        points: (..., 3) points in the source frame [m]; float32 stays float32 (the arithmetic
            is done in the points' precision), anything else is computed in float64.

    Returns:
        (..., 3) points in the target frame [m].
    """
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points)
    if not np.issubdtype(p.dtype, np.floating):
        p = p.astype(np.float64)
    if T.shape != (4, 4) or p.shape[-1:] != (3,):
        raise ValueError(f"expected T (4, 4) and points (..., 3), got {T.shape}, {p.shape}")
    return p @ T[:3, :3].T.astype(p.dtype) + T[:3, 3].astype(p.dtype)
