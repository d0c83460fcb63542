"""Superquadric recognition by optimisation, without training: one segment -> one superquadric.

Every object rests upright on the table plane: its body z axis is vertical and its bottom lies at
the table height, so the centre height is ``table_z + a3`` and the pose has one free angle, the
yaw. A box lying on any face is such an upright box (with its sizes permuted); a cylinder is
assumed to stand on one of its caps (a cylinder lying on its side is not modelled).

1. Initialisation from the segment: the oriented minimum-area rectangle of the xy footprint
   (rotating calipers over its convex hull) gives the centre, the yaw and a1, a2; a high quantile
   of the heights gives the top, hence a3.
2. ``scipy.optimize.least_squares`` of the signed radial distance (SQPD-Net eq. 8) of at most
   ``max_points`` segment points. With ``snap`` (the default, appendix C.2) one fit per class,
   with the class's exponents fixed: a box over (x, y, yaw, a1, a2, a3), e1 = e2 = 0.2, and a
   cylinder over (x, y, yaw, r, a3), e1 = 0.2, e2 = 1; the lower cost gives the class. Without
   ``snap`` the exponents are free in [0.2, 1.7] (x, y, yaw, a1, a2, a3, e1, e2), fitted once from
   the box start and once from the cylinder start; the lower cost wins and the class is cylinder
   if its e2 reaches ``cylinder_e2``. Only the visible top and sides carry points; the table
   constraint and the footprint initialisation keep the unobserved side and bottom in place.

Measured on ``tests/data/push_small`` (see ``tests/unit/test_perception_geometric.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import ConvexHull, QhullError

from sqpd_core.data.objects import BOX_EXPONENTS, CYLINDER_EXPONENTS, ShapeClass
from sqpd_core.superquadrics.functions import (
    EXPONENT_MAX,
    EXPONENT_MIN,
    body_signed_radial_distance,
    signed_radial_distance,
)

#: Relative forward-difference step of the fit's Jacobian (scipy's default for float64) [-].
JACOBIAN_STEP = 1.5e-8


@dataclass(frozen=True)
class FitConfig:
    """Superquadric fitting of one segment, base frame (z up)."""

    max_points: int = 150  # the optimisation uses at most this many points of a segment
    top_quantile: float = 0.98  # the segment's top is this quantile of its heights [-]
    min_size: float = 0.003  # smallest half-extent [m]
    max_size: float = 0.3  # largest half-extent [m]
    cylinder_e2: float = 0.6  # a fitted e2 at or above this makes a cylinder [-]
    snap: bool = True  # set the class exponents and refit (appendix C.2)
    max_evaluations: int = 50  # least-squares function evaluations per start

    def __post_init__(self) -> None:
        if self.max_points < 4:
            raise ValueError(f"max_points must be >= 4, got {self.max_points}")
        if not 0.5 <= self.top_quantile <= 1:
            raise ValueError(f"top_quantile must lie in [0.5, 1], got {self.top_quantile}")
        if not 0 < self.min_size < self.max_size or not math.isfinite(self.max_size):
            raise ValueError(f"need 0 < min_size < max_size [m], got {self.min_size}, "
                             f"{self.max_size}")
        if not EXPONENT_MIN < self.cylinder_e2 < EXPONENT_MAX:
            raise ValueError(f"cylinder_e2 must lie in ({EXPONENT_MIN}, {EXPONENT_MAX}), got "
                             f"{self.cylinder_e2}")
        if self.max_evaluations < 1:
            raise ValueError(f"max_evaluations must be >= 1, got {self.max_evaluations}")


@dataclass(frozen=True, eq=False)
class FittedSuperquadric:
    """One recognised object.

    Attributes:
        pose: (4, 4) float64, superquadric body frame in the base frame (body z vertical).
        sizes: (3,) float64, half-extents a1 a2 a3 [m] along the body axes.
        e1, e2: shape exponents in [0.2, 1.7] (the class's when snapped).
        shape_class: box or cylinder.
        fit_error: mean |radial distance| of the segment's points to the surface [m].
    """

    pose: np.ndarray
    sizes: np.ndarray
    e1: float
    e2: float
    shape_class: ShapeClass
    fit_error: float


def footprint_rectangle(xy: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Oriented minimum-area rectangle around planar points (rotating calipers on the hull).

    Args:
        xy: (K, 2) float64, base-frame x y [m], K >= 1.

    Returns:
        centre (2,) float64 [m], yaw [rad] of its first side in [0, pi/2), half-extents (2,)
        float64 [m] along that side and the next (a zero extent for collinear points).
    """
    try:
        hull = xy[ConvexHull(xy).vertices]
    except (QhullError, ValueError):  # fewer than 3 points, or all collinear
        hull = xy
    edges = np.diff(np.concatenate([hull, hull[:1]]), axis=0)
    angles = np.mod(np.arctan2(edges[:, 1], edges[:, 0]), math.pi / 2)
    angles = np.unique(np.concatenate([angles, [0.0]]))
    cos, sin = np.cos(angles), np.sin(angles)
    u = hull @ np.stack([cos, sin])  # (H, A): coordinates along the first side
    v = hull @ np.stack([-sin, cos])
    area = np.ptp(u, axis=0) * np.ptp(v, axis=0)
    best = int(np.argmin(area))
    mid_u = (u[:, best].max() + u[:, best].min()) / 2
    mid_v = (v[:, best].max() + v[:, best].min()) / 2
    centre = mid_u * np.array([cos[best], sin[best]]) + mid_v * np.array([-sin[best], cos[best]])
    half = np.array([np.ptp(u[:, best]), np.ptp(v[:, best])]) / 2
    return centre, float(angles[best]), half


def _pose(x: float, y: float, yaw: float, z: float) -> np.ndarray:
    """(4, 4) float64 pose: rotation by ``yaw`` about +z, translation (x, y, z) [m]."""
    pose = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:3, 3] = (x, y, z)
    return pose


def _batched_residuals(points: np.ndarray, table_z: float, shape_class: ShapeClass | None,
                       params: np.ndarray) -> np.ndarray:
    """Signed radial distances (B, K) [m] of ``points`` (K, 3) for B parameter vectors (B, n).

    Free fit (``shape_class`` None): (x, y, yaw, a1, a2, a3, e1, e2). Snapped box:
    (x, y, yaw, a1, a2, a3). Snapped cylinder: (x, y, yaw, r, a3).
    """
    e1: np.ndarray | float
    e2: np.ndarray | float
    if shape_class is None:
        size, e1, e2 = params[:, 3:6], params[:, 6:7], params[:, 7:8]
    elif shape_class is ShapeClass.BOX:
        size, (e1, e2) = params[:, 3:6], BOX_EXPONENTS
    else:
        size, (e1, e2) = params[:, [3, 3, 4]], CYLINDER_EXPONENTS
    c, s = np.cos(params[:, 2:3]), np.sin(params[:, 2:3])
    dx, dy = points[None, :, 0] - params[:, 0:1], points[None, :, 1] - params[:, 1:2]
    body = np.stack([c * dx + s * dy, -s * dx + c * dy,
                     points[None, :, 2] - (table_z + size[:, 2:3])], axis=-1)
    return body_signed_radial_distance(body, size[:, None, :], e1, e2)


def _solve(points: np.ndarray, table_z: float, shape_class: ShapeClass | None,
           start: np.ndarray, config: FitConfig) -> tuple[np.ndarray, float]:
    """Bounded least squares from ``start``; returns the parameters and the cost (sum r^2 / 2).

    The Jacobian is the forward difference of all parameters in one batched evaluation (a step
    that would leave the bounds is taken backwards), which is what makes a fit take
    milliseconds instead of one Python call per parameter.
    """
    n_sizes = 2 if shape_class is ShapeClass.CYLINDER else 3
    low = np.array([-np.inf, -np.inf, -np.inf] + [config.min_size] * n_sizes
                   + ([EXPONENT_MIN] * 2 if shape_class is None else []))
    high = np.array([np.inf, np.inf, np.inf] + [config.max_size] * n_sizes
                    + ([EXPONENT_MAX] * 2 if shape_class is None else []))
    start = np.clip(start, low + 1e-9, high - 1e-9)

    def residuals(p: np.ndarray) -> np.ndarray:
        return _batched_residuals(points, table_z, shape_class, p[None])[0]

    def jacobian(p: np.ndarray) -> np.ndarray:
        step = JACOBIAN_STEP * np.maximum(np.abs(p), 1.0)
        step = np.where(p + step > high, -step, step)
        shifted = np.vstack([p, p + np.diag(step)])
        values = _batched_residuals(points, table_z, shape_class, shifted)
        return np.asarray(((values[1:] - values[0]) / step[:, None]).T)

    result = least_squares(residuals, start, jac=jacobian, bounds=(low, high), x_scale="jac",
                           max_nfev=config.max_evaluations)
    return np.asarray(result.x, dtype=np.float64), float(result.cost)


def fit_superquadric(points: np.ndarray, table_z: float, config: FitConfig,
                     rng: np.random.Generator) -> FittedSuperquadric:
    """Fit one upright superquadric resting on the table to a segment (module docstring).

    Args:
        points: (K, 3) float, base frame [m], one object's points, K >= 4, finite.
        table_z: table height [m] under the object.
        config: fitting settings.
        rng: draws the subsample of segments with more than ``config.max_points`` points.

    Returns:
        The :class:`FittedSuperquadric`; its ``fit_error`` is over all K points.

    Raises:
        ValueError: if ``points`` is not finite (K, 3) with K >= 4.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4 \
            or not np.isfinite(points).all():
        raise ValueError(f"points: expected finite (K, 3) with K >= 4, got {points.shape}")
    sample = points
    if len(points) > config.max_points:
        sample = points[np.sort(rng.choice(len(points), config.max_points, replace=False))]
    centre, yaw, half = footprint_rectangle(sample[:, :2])
    half = np.maximum(half, config.min_size)
    top = float(np.quantile(sample[:, 2], config.top_quantile))
    a3 = max((top - table_z) / 2, config.min_size)
    radius = float(half.mean())
    if config.snap:
        box, box_cost = _solve(sample, table_z, ShapeClass.BOX,
                               np.array([*centre, yaw, *half, a3]), config)
        cylinder, cylinder_cost = _solve(sample, table_z, ShapeClass.CYLINDER,
                                         np.array([*centre, yaw, radius, a3]), config)
        if box_cost <= cylinder_cost:
            shape_class, (x, y, angle), sizes = ShapeClass.BOX, box[:3], box[3:6]
            e1, e2 = BOX_EXPONENTS
        else:
            shape_class, (x, y, angle) = ShapeClass.CYLINDER, cylinder[:3]
            sizes = np.array([cylinder[3], cylinder[3], cylinder[4]])
            e1, e2 = CYLINDER_EXPONENTS
    else:
        starts = (np.array([*centre, yaw, *half, a3, *BOX_EXPONENTS]),
                  np.array([*centre, yaw, radius, radius, a3, *CYLINDER_EXPONENTS]))
        free = min((_solve(sample, table_z, None, start, config) for start in starts),
                   key=lambda fit: fit[1])[0]
        shape_class = ShapeClass.CYLINDER if free[7] >= config.cylinder_e2 else ShapeClass.BOX
        (x, y, angle), sizes, (e1, e2) = free[:3], free[3:6], free[6:8]
    pose = _pose(x, y, math.remainder(angle, 2 * math.pi), table_z + sizes[2])
    error = float(np.mean(np.abs(signed_radial_distance(points, sizes, e1, e2, pose))))
    return FittedSuperquadric(pose=pose, sizes=np.asarray(sizes, dtype=np.float64),
                              e1=float(e1), e2=float(e2), shape_class=shape_class,
                              fit_error=error)


def fit_objects(points: np.ndarray, labels: np.ndarray, table_z: float, config: FitConfig,
                rng: np.random.Generator) -> list[FittedSuperquadric]:
    """Fit one superquadric per labelled segment.

    Args:
        points: (M, 3) float, base frame [m].
        labels: (M,) int, 0 = no object, 1..K = segments (e.g. from
            :func:`~sqpd_core.perception.segmentation.segment_cloud`); segments with fewer than
            4 points are skipped.
        table_z: table height [m].
        config: fitting settings.
        rng: as for :func:`fit_superquadric`.

    Returns:
        The fits in increasing label order (empty for no segment).
    """
    labels = np.asarray(labels)
    if labels.shape != (len(points),):
        raise ValueError(f"labels: expected ({len(points)},), got {labels.shape}")
    fits = []
    for label in np.unique(labels[labels > 0]):
        segment = np.asarray(points)[labels == label]
        if len(segment) >= 4:
            fits.append(fit_superquadric(segment, table_z, config, rng))
    return fits
