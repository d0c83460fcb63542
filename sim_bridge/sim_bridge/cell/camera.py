"""Pinhole depth-camera maths for the simulated Azure Kinect (numpy only, no pybullet).

Frames: the camera frame is ``depth_camera_link`` with optical axes (x right, y down, z
forward), as the Azure Kinect ROS driver publishes. A camera pose is ``base <- optical``, a
(4, 4) float64 rigid transform in metres. Pixel (u, v) = (column, row), the centre of the
top-left pixel at (0, 0), so ``u = fx x / z + cx`` and ``v = fy y / z + cy``.

OpenGL (PyBullet's renderer) looks along its camera's -z with y up, so its camera frame is the
optical frame with the y and z axes negated; matrices for PyBullet are returned as 16 floats in
column-major order, as ``computeViewMatrix``/``computeProjectionMatrix`` return them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sqpd_core.geometry.transforms import invert_pose

__all__ = [
    "CameraFrame",
    "add_depth_noise",
    "add_point_noise",
    "backproject_depth",
    "depth_from_zbuffer",
    "intrinsics_matrix",
    "opengl_projection_matrix",
    "opengl_view_matrix",
    "project_points",
]

FloatArray = NDArray[np.float64]

#: Optical frame -> OpenGL camera frame (x kept, y and z negated); its own inverse.
_OPTICAL_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """One depth capture, laid out like the Azure Kinect driver's organised ``/points2``.

    Attributes:
        depth: (H, W) float32 depth along the optical axis [m], NaN where invalid (nothing
            seen, or outside the camera's operating range).
        points: (H, W, 3) float32 points in ``depth_camera_link`` (optical) [m], NaN where
            ``depth`` is NaN.
        labels: (H, W) uint32 ground-truth segmentation: ``i + 1`` where object ``i`` of the
            world is seen, 0 elsewhere (table, robot, ground, background, invalid pixels).
        camera_info_K: (3, 3) float64 intrinsic matrix [px], as in ``depth/camera_info``.
        camera_pose: (4, 4) float64 pose of ``depth_camera_link`` in the base frame [m].
    """

    depth: NDArray[np.float32]
    points: NDArray[np.float32]
    labels: NDArray[np.uint32]
    camera_info_K: FloatArray  # noqa: N815 - named after CameraInfo.K
    camera_pose: FloatArray


def intrinsics_matrix(fx: float, fy: float, cx: float, cy: float) -> FloatArray:
    """(3, 3) float64 pinhole matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px]."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def _check_intrinsics(K: ArrayLike) -> FloatArray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"K must be a finite (3, 3) matrix with fx, fy > 0, got {K}")
    return K


def backproject_depth(depth: ArrayLike, K: ArrayLike) -> NDArray[np.float32]:
    """Organised point cloud of a depth image.

    Args:
        depth: (H, W) float depth along the optical axis [m]; NaN (or any non-finite value)
            marks an invalid pixel.
        K: (3, 3) intrinsic matrix [px].

    Returns:
        (H, W, 3) float32 points (x, y, z) in the optical frame [m]; NaN where ``depth`` is
        not finite.
    """
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {d.shape}")
    K = _check_intrinsics(K)
    height, width = d.shape
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    x = (u - K[0, 2] - K[0, 1] * (v - K[1, 2]) / K[1, 1]) / K[0, 0] * d
    y = (v - K[1, 2]) / K[1, 1] * d
    points = np.stack([x, y, d], axis=-1)
    points[~np.isfinite(d)] = np.nan
    return points.astype(np.float32)


def project_points(points: ArrayLike, K: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Pinhole projection of points given in the optical frame.

    Args:
        points: (..., 3) float points in the optical frame [m].
        K: (3, 3) intrinsic matrix [px].

    Returns:
        uv: (..., 2) float64 pixel coordinates (u = column, v = row) [px]; meaningless where
            the depth is <= 0.
        depth: (...,) float64 optical z [m].
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise ValueError(f"points must be (..., 3), got shape {p.shape}")
    K = _check_intrinsics(K)
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uvw = p @ K.T
        uv = uvw[..., :2] / z[..., None]
    return uv, z.copy()


def opengl_view_matrix(camera_pose: ArrayLike) -> tuple[float, ...]:
    """PyBullet ``viewMatrix`` of a camera pose.

    Args:
        camera_pose: (4, 4) rigid transform, world <- optical camera frame [m].

    Returns:
        16 floats, column-major: the world -> OpenGL-camera transform.
    """
    gl_to_world = np.asarray(camera_pose, dtype=np.float64) @ _OPTICAL_TO_OPENGL
    view = invert_pose(gl_to_world)
    return tuple(float(v) for v in view.T.ravel())


def opengl_projection_matrix(
    K: ArrayLike,
    width: int,
    height: int,
    near: float,
    far: float,
    sample_offset: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, ...]:
    """PyBullet ``projectionMatrix`` reproducing the pinhole ``K`` on a W x H image.

    An ideal rasteriser samples pixel (u, v) at its centre: clip x = ``2 (u + 0.5) / W - 1``,
    clip y = ``1 - 2 (v + 0.5) / H`` (row 0 on top). A renderer that samples pixel (u, v) at
    (u + du, v + dv) of the matrix instead is compensated by ``sample_offset = (du, dv)`` [px]
    (the principal point is moved by it), so rendered pixel (u, v) shows the ray of pixel
    (u, v) of ``K``. Depth uses the standard OpenGL mapping between ``near`` and ``far`` [m]
    (see :func:`depth_from_zbuffer`).

    Returns:
        16 floats, column-major.
    """
    K = _check_intrinsics(K)
    if not 0.0 < near < far:
        raise ValueError(f"need 0 < near < far, got near={near}, far={far}")
    cx, cy = K[0, 2] + sample_offset[0], K[1, 2] + sample_offset[1]
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * K[0, 0] / width
    P[0, 1] = -2.0 * K[0, 1] / width
    P[0, 2] = 1.0 - 2.0 * (cx + 0.5) / width
    P[1, 1] = 2.0 * K[1, 1] / height
    P[1, 2] = 2.0 * (cy + 0.5) / height - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return tuple(float(v) for v in P.T.ravel())


def depth_from_zbuffer(zbuffer: ArrayLike, near: float, far: float) -> FloatArray:
    """Linear depth of an OpenGL depth buffer.

    Args:
        zbuffer: (H, W) float depth-buffer values in [0, 1] (1 = far plane, nothing drawn).
        near, far: the clip planes of the projection [m].

    Returns:
        (H, W) float64 depth along the optical axis [m]; NaN where the buffer is at the far
        plane (nothing rasterised).
    """
    zb = np.asarray(zbuffer, dtype=np.float64)
    depth = far * near / (far - (far - near) * zb)
    depth[zb >= 1.0] = np.nan
    return depth


def add_point_noise(points: ArrayLike, std: float, rng: np.random.Generator) -> FloatArray:
    """Appendix C.1 point noise: ``x -> x + m v``, v uniform on S^2, m ~ N(0, std^2).

    One draw per point, NaN points included (they stay NaN), so the number of random numbers
    consumed depends only on the array shape.

    Args:
        points: (..., 3) float points [m], any frame.
        std: standard deviation of m [m], >= 0.
        rng: the random source.

    Returns:
        (..., 3) float64 noisy points [m], same frame.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise ValueError(f"points must be (..., 3), got shape {p.shape}")
    if not std >= 0.0:
        raise ValueError(f"std must be >= 0, got {std}")
    direction = rng.standard_normal(p.shape)
    direction /= np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-12)
    magnitude = rng.normal(0.0, std, p.shape[:-1]) if std > 0 else np.zeros(p.shape[:-1])
    return p + magnitude[..., None] * direction


def add_depth_noise(
    depth: ArrayLike, base: float, scale: float, rng: np.random.Generator
) -> FloatArray:
    """Gaussian depth noise with ``sigma = base + scale * depth`` (NaN stays NaN).

    Args:
        depth: (H, W) float depth [m].
        base: constant part of sigma [m]. scale: part proportional to depth [m/m].
        rng: the random source (one draw per pixel).

    Returns:
        (H, W) float64 noisy depth [m].
    """
    d = np.asarray(depth, dtype=np.float64)
    return d + rng.standard_normal(d.shape) * (base + scale * d)
