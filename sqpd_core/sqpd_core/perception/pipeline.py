"""The preprocessing of a live camera cloud: camera frame -> base frame -> workspace crop -> table
plane (RANSAC, :mod:`.table`) -> table removal -> exactly ``num_points`` object points.

This is what the ``cloud_preprocessor`` node runs on every ``/points2`` frame. Unlike
:func:`.preprocess.preprocess_cloud` (the dataset path, which cuts at the calibrated table height
and must keep stored datasets byte-identical), the table here is *found* in the cloud: the crop
keeps a band below the cell's table height, RANSAC fits the plane with the cell's height as its
prior, and the points on or below the plane are removed. The workspace box and the table prior
come from :class:`sqpd_core.cell.CellGeometry`, their one owner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from sqpd_core.cell import CellGeometry
from sqpd_core.geometry import transform_points
from sqpd_core.perception.preprocess import resample
from sqpd_core.perception.table import TableConfig, TableFit, fit_table


@dataclass(frozen=True)
class PipelineConfig:
    """Crop, table fit and output size of :func:`preprocess_scene`, base frame (z up)."""

    geometry: CellGeometry = field(default_factory=CellGeometry)  # table prior, workspace box
    table: TableConfig = field(default_factory=TableConfig)  # RANSAC and removal margin
    crop_below_table: float = 0.02  # the crop keeps points down to table_z - this [m]
    max_fit_points: int = 4096  # RANSAC runs on at most this many points of the crop (drawn)
    min_object_points: int = 10  # fewer object points than this: no objects (stray noise)
    outlier_radius: float = 0.01  # object points need neighbours within this radius [m] ...
    outlier_neighbours: int = 6  # ... at least this many, else they are stray returns
    num_points: int = 2048  # output size (appendix C.1)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.crop_below_table) and self.crop_below_table >= 0):
            raise ValueError(f"crop_below_table must be finite and >= 0 [m], got "
                             f"{self.crop_below_table}")
        if not (math.isfinite(self.outlier_radius) and self.outlier_radius > 0):
            raise ValueError(f"outlier_radius must be finite and > 0 [m], got "
                             f"{self.outlier_radius}")
        for name in ("max_fit_points", "min_object_points", "num_points"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.max_fit_points < self.table.min_inliers:
            raise ValueError(f"max_fit_points ({self.max_fit_points}) must be >= the table's "
                             f"min_inliers ({self.table.min_inliers})")


@dataclass(frozen=True, eq=False)
class SceneCloud:
    """The object points of one camera frame, base frame.

    Attributes:
        points: (num_points, 3) float32 [m], base frame, the resampled object points; (0, 3) when
            there are no objects.
        table: the table plane found in the crop (base frame, see :class:`.table.TableFit`; its
            ``inliers`` mask is over the crop's points).
        object_points: object points found before resampling (0 when there are none).
        reason: why there are no objects ('' when there are).
        labels: (num_points,) uint32 labels carried over from the input points when
            :func:`preprocess_scene` was given some (evaluation: the simulator's ground truth),
            else None.
    """

    points: np.ndarray
    table: TableFit
    object_points: int
    reason: str
    labels: np.ndarray | None = None

    @property
    def has_objects(self) -> bool:
        return len(self.points) > 0


def camera_to_base(cloud: np.ndarray, base_to_camera: np.ndarray) -> np.ndarray:
    """The finite points of a camera cloud, in the base frame.

    Args:
        cloud: (H, W, 3) organized or (M, 3) float32 [m], camera optical frame
            (``depth_camera_link``: x right, y down, z forward); NaN for no return.
        base_to_camera: (4, 4) float64 pose of the camera in the base frame [m].

    Returns:
        (K, 3) float64 [m], base frame, the K finite points in row-major order.
    """
    if cloud.ndim not in (2, 3) or cloud.shape[-1] != 3:
        raise ValueError(f"cloud: expected (H, W, 3) or (M, 3), got {cloud.shape}")
    if base_to_camera.shape != (4, 4) or not np.all(np.isfinite(base_to_camera)):
        raise ValueError(f"base_to_camera: expected a finite (4, 4) pose, got "
                         f"{base_to_camera.shape}")
    flat = cloud.reshape(-1, 3)
    return transform_points(base_to_camera, flat[np.isfinite(flat).all(axis=1)].astype(np.float64))


def crop_mask(points: np.ndarray, config: PipelineConfig) -> np.ndarray:
    """(M,) bool: base-frame points (M, 3) [m] inside the workspace footprint, at most
    ``workspace_height`` above the table and at most ``crop_below_table`` below it."""
    cell = config.geometry
    (x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi) = cell.workspace_bounds
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    return ((x >= x_lo) & (x <= x_hi) & (y >= y_lo) & (y <= y_hi)
            & (z >= z_lo - config.crop_below_table) & (z <= z_hi))


def dense_mask(points: np.ndarray, radius: float, neighbours: int) -> np.ndarray:
    """(M,) bool: the points (M, 3) [m] with at least ``neighbours`` others within ``radius``
    [m]. Drops the stray returns a depth camera makes at depth edges (flying pixels), which the
    resampling to ``num_points`` would otherwise multiply into spurious clusters."""
    if not len(points):
        return np.zeros(0, dtype=bool)
    counts = cKDTree(points).query_ball_point(points, radius, return_length=True)
    return np.asarray(counts > neighbours, dtype=bool)  # the count includes the point itself


def preprocess_scene(cloud: np.ndarray, base_to_camera: np.ndarray, config: PipelineConfig,
                     rng: np.random.Generator, labels: np.ndarray | None = None) -> SceneCloud:
    """One camera frame -> exactly ``config.num_points`` object points in the base frame.

    Steps: camera -> base frame (:func:`camera_to_base`), workspace crop (:func:`crop_mask`),
    table plane by RANSAC on at most ``max_fit_points`` crop points drawn by ``rng`` (height prior
    ``geometry.table_z``; the prior plane where RANSAC finds none), removal of the points within
    the table's ``removal_margin`` of the plane or below it, and of any left below the workspace
    box (a plane fitted up to ``max_height_offset`` under the prior leaves such points), and of
    stray returns (:func:`dense_mask`), then
    :func:`.preprocess.resample` to ``num_points`` (a subset without replacement when there are
    more; the midpoints of random nearest-neighbour pairs added when there are fewer).

    Args:
        cloud: (H, W, 3) or (M, 3) float32 [m], camera optical frame, NaN for no return.
        base_to_camera: (4, 4) float64 camera pose in the base frame [m].
        config: crop, table and output settings.
        rng: draws the RANSAC subset, its hypotheses and the resampling.
        labels: optional (H, W) or (M,) int labels of the input points, carried through to
            :attr:`SceneCloud.labels` (the random draws are the same with or without them).

    Returns:
        The :class:`SceneCloud`; with fewer than ``min_object_points`` object points, no points
        and a ``reason``.
    """
    if labels is not None and np.size(labels) * 3 != np.size(cloud):
        raise ValueError(f"labels: expected one per input point ({np.size(cloud) // 3}), got "
                         f"{np.size(labels)}")
    base = camera_to_base(cloud, base_to_camera)
    in_crop = crop_mask(base, config)
    crop = base[in_crop]
    table_z = config.geometry.table_z
    fit_points = crop
    if len(crop) > config.max_fit_points:
        fit_points = crop[rng.choice(len(crop), size=config.max_fit_points, replace=False)]
    plane = fit_table(fit_points, config.table, rng=rng, height_prior=table_z)
    heights = crop @ plane.plane[:3] + plane.plane[3]
    on_table = heights <= config.table.removal_margin
    table = TableFit(plane=plane.plane, inliers=on_table, used_prior=plane.used_prior)
    kept = ~on_table & (crop[:, 2] >= table_z)
    kept[kept] = dense_mask(crop[kept], config.outlier_radius, config.outlier_neighbours)
    objects = crop[kept]
    if len(objects) < config.min_object_points:
        reason = (f"no objects: {len(objects)} points above the table in the workspace "
                  f"(fewer than {config.min_object_points}; {len(base)} finite points, "
                  f"{len(crop)} in the crop)")
        return SceneCloud(np.zeros((0, 3), dtype=np.float32), table, len(objects), reason,
                          None if labels is None else np.zeros(0, dtype=np.uint32))
    if labels is None:
        points, _ = resample(objects.astype(np.float32), None, config.num_points, rng)
        return SceneCloud(points, table, len(objects), "")
    finite = np.isfinite(cloud.reshape(-1, 3)).all(axis=1)
    object_labels = np.asarray(labels).reshape(-1)[finite][in_crop][kept].astype(np.uint32)
    points, point_labels = resample(objects.astype(np.float32), object_labels,
                                    config.num_points, rng)
    return SceneCloud(points, table, len(objects), "", point_labels)
