"""Table plane by RANSAC, and removal of the table points from a base-frame cloud.

The cloud is usually already cropped to the workspace and cut at a height above the calibrated
table (:mod:`.preprocess`), so only a few noisy table points may be left next to many object
points. A plain RANSAC would then return an object's top face or side. Here a candidate plane is
accepted as the table only if its normal is within ``max_tilt`` of +z and, when a height prior is
given, its height is within ``max_height_offset`` of the prior (only points within that band take
part in the fit). A rejected candidate's inliers are set aside and RANSAC runs again on the rest,
up to ``max_planes`` times; with no acceptable plane the prior height is the table.

RANSAC is done here in numpy with a seeded generator rather than by open3d's
``PointCloud.segment_plane``: open3d 0.20 scores its hypotheses in parallel threads, and even with
``open3d.utility.random.seed`` set, 5 of the 200 clouds of ``tests/data/push_small`` gave a
different plane on a second identical call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TableConfig:
    """RANSAC table detection and table-point removal, base frame (z up)."""

    distance_threshold: float = 0.002  # RANSAC inlier distance to the plane [m]
    num_iterations: int = 500  # RANSAC iterations per candidate plane
    min_inliers: int = 20  # a candidate plane needs at least this many inliers
    max_planes: int = 5  # candidate planes tried before falling back to the prior
    max_tilt: float = math.radians(5.0)  # largest angle between the table normal and +z [rad]
    max_height_offset: float = 0.01  # largest |plane height - prior| [m]; also the fit's band
    removal_margin: float = 0.003  # points below plane + this are table [m]

    def __post_init__(self) -> None:
        for name in ("distance_threshold", "max_height_offset"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be finite and > 0 [m], got {value}")
        if not (math.isfinite(self.removal_margin) and self.removal_margin >= 0):
            raise ValueError(f"removal_margin must be finite and >= 0 [m], got "
                             f"{self.removal_margin}")
        if not 0 < self.max_tilt < math.pi / 2:
            raise ValueError(f"max_tilt must lie in (0, pi/2) [rad], got {self.max_tilt}")
        for name in ("num_iterations", "min_inliers", "max_planes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.min_inliers < 3:
            raise ValueError(f"min_inliers must be >= 3 (a plane needs 3 points), got "
                             f"{self.min_inliers}")


@dataclass(frozen=True, eq=False)
class TableFit:
    """The table plane found in a cloud.

    Attributes:
        plane: (4,) float64, (a, b, c, d) with a x + b y + c z + d = 0 for base-frame points [m],
            (a, b, c) the unit normal pointing up (c > 0); a x + b y + c z + d is the signed
            height above the plane [m].
        inliers: (M,) bool, the input points within ``removal_margin`` of the plane or below it
            (the table points).
        used_prior: True if no acceptable plane was found and the prior height is the table.
    """

    plane: np.ndarray
    inliers: np.ndarray
    used_prior: bool

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """(K,) float64, the plane's z [m] at base-frame points ``xy`` (K, 2) [m]."""
        a, b, c, d = self.plane
        return np.asarray(-(a * xy[:, 0] + b * xy[:, 1] + d) / c, dtype=np.float64)


def _ransac_plane(points: np.ndarray, config: TableConfig, rng: np.random.Generator
                  ) -> tuple[np.ndarray, np.ndarray]:
    """One RANSAC plane, refined by least squares on its inliers.

    All ``num_iterations`` hypotheses (planes through 3 drawn points) are scored at once; the
    first with the most inliers wins, then the plane is refitted (SVD) to its inliers twice.

    Args:
        points: (K, 3) float64 base frame [m], K >= 3.
        rng: draws the hypotheses.

    Returns:
        (4,) float64 plane with a unit normal, c >= 0, and (I,) int64 indices of its inliers.
    """
    triples = points[rng.integers(0, len(points), size=(config.num_iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    length = np.linalg.norm(normals, axis=1)
    valid = length > 1e-12
    normals = normals[valid] / length[valid, None]
    if not len(normals):
        return np.array([0.0, 0.0, 1.0, 0.0]), np.zeros(0, dtype=np.int64)
    offsets = -np.einsum("ij,ij->i", normals, triples[valid, 0])
    counts = (np.abs(points @ normals.T + offsets) <= config.distance_threshold).sum(axis=0)
    best = int(np.argmax(counts))
    plane = np.append(normals[best], offsets[best])
    for _ in range(2):
        inliers = np.flatnonzero(np.abs(points @ plane[:3] + plane[3])
                                 <= config.distance_threshold)
        if len(inliers) < 3:
            break
        centre = points[inliers].mean(axis=0)
        normal = np.linalg.svd(points[inliers] - centre, full_matrices=False)[2][2]
        plane = np.append(normal, -normal @ centre)
    if plane[2] < 0:
        plane = -plane
    inliers = np.flatnonzero(np.abs(points @ plane[:3] + plane[3]) <= config.distance_threshold)
    return plane, inliers


def fit_table(points: np.ndarray, config: TableConfig, *, rng: np.random.Generator,
              height_prior: float | None) -> TableFit:
    """Find the table plane of a base-frame cloud and mark its points.

    Args:
        points: (M, 3) float, base frame [m]; non-finite rows are never table points.
        config: RANSAC and acceptance settings.
        rng: draws the RANSAC hypotheses.
        height_prior: expected table height [m] (e.g. ``CellGeometry.table_z`` or a measured
            one), or None for no height gate.

    Returns:
        The plane, the table-point mask (M,) and whether the prior was used.

    Raises:
        ValueError: if ``points`` is not (M, 3), or no acceptable plane exists and
            ``height_prior`` is None.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points: expected (M, 3), got {points.shape}")
    finite = np.isfinite(points).all(axis=1)
    candidates = np.flatnonzero(finite)
    if height_prior is not None:
        band = np.abs(points[candidates, 2] - height_prior) <= config.max_height_offset
        candidates = candidates[band]
    plane: np.ndarray | None = None
    for _ in range(config.max_planes):
        if len(candidates) < config.min_inliers:
            break
        model, inliers = _ransac_plane(points[candidates], config, rng)
        if len(inliers) < config.min_inliers:
            break
        level = TableFit(model, np.zeros(0, dtype=bool), False).height_at(
            points[candidates[inliers], :2].mean(axis=0, keepdims=True))[0]
        flat = math.acos(min(1.0, float(model[2]))) <= config.max_tilt
        if flat and (height_prior is None
                     or abs(level - height_prior) <= config.max_height_offset):
            plane = model
            break
        candidates = np.delete(candidates, inliers)
    used_prior = plane is None
    if plane is None:
        if height_prior is None:
            raise ValueError("no near-horizontal table plane found and no height prior given")
        plane = np.array([0.0, 0.0, 1.0, -height_prior])
    with np.errstate(invalid="ignore"):
        table = points @ plane[:3] + plane[3] <= config.removal_margin
    return TableFit(plane=plane, inliers=table & finite, used_prior=used_prior)


def remove_table(points: np.ndarray, config: TableConfig, *, rng: np.random.Generator,
                 height_prior: float | None) -> tuple[np.ndarray, TableFit]:
    """The points that are not table (nor non-finite), and the table fit.

    Args:
        points: (M, 3) float, base frame [m].
        config, rng, height_prior: as for :func:`fit_table`.

    Returns:
        (K, 3) points of the input dtype, base frame [m], in input order, and the :class:`TableFit`
        (its mask is over the M input points).
    """
    fit = fit_table(points, config, rng=rng, height_prior=height_prior)
    keep = ~fit.inliers & np.isfinite(points).all(axis=1)
    return points[keep], fit
