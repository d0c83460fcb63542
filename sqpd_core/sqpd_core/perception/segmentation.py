"""Geometric instance segmentation of a table-free base-frame cloud (no training).

Locally convex connected patches: two objects that touch meet at a *concave* crease (the top of
the lower one runs into the side of the taller one, or a depth step), while the visible surface of
one convex object (box, cylinder, seen from any side) has only convex or flat connections.

0. One point per ``voxel_size`` voxel is segmented; the other points of its voxel copy its
   label (the 2048-point scene cloud of a small object is mostly midpoints of its few camera
   points, near-copies whose PCA normals would be noise).
1. Normals by PCA of the ``normal_neighbours`` nearest points, oriented towards the camera
   (``viewpoint``: every visible surface faces it).
2. A radius graph on the points with heights scaled by ``z_scale`` (the side faces of an object,
   seen at a grazing angle, come as rows a centimetre or more apart in height; the scaling keeps
   them connected).
3. An edge p -> q is cut as concave if q lies above p's tangent plane, (q - p) . n_p, or p above
   q's, (p - q) . n_q, by more than ``max(concave_tolerance, |q - p| sin(concave_angle))``. Where
   the normals differ by more than ``crease_angle`` the edge must be strictly convex (both below
   ``-concave_tolerance``): a point right on a concave crease has a normal blended from both
   faces and would otherwise pass as convex.
4. Connected components of the remaining graph; components under ``min_cluster_points`` join the
   nearest large component within ``attach_radius`` (in the scaled space), else they are noise
   (label 0).

Measured on the 200 clouds of ``tests/data/push_small`` (table removed by
:func:`~sqpd_core.perception.table.fit_table`): mIoU 0.88, object count right in 79 % of the
clouds, about 30 ms per cloud (0.86 / 75 % without the crease rule of step 3); most errors are two
touching objects of about the same height left as one. A split of clusters by the vertical
plane that minimises the parts' extruded convex hulls was tried first and did worse (mIoU 0.82
on 100 of the clouds): a tall cylinder seen only from its side is a curved shell whose hull
halves are much smaller than the whole, so single objects were split.

:class:`GeometricSegmenter` adds the join / split by superquadric fit error of
:mod:`~sqpd_core.perception.splitting` (two objects of one height that touch have no concave
crease). :class:`Segmenter` is the interface the learned segmenter (DGCNN) implements as well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from sqpd_core.cell import CellGeometry
from sqpd_core.perception.fitting import FitConfig
from sqpd_core.perception.splitting import SplitConfig, join_pieces, split_merged


class Segmenter(Protocol):
    """Instance segmentation of a table-free cloud."""

    def segment(self, points: np.ndarray) -> np.ndarray:
        """Label each point.

        Args:
            points: (M, 3) float, base frame [m], table removed.

        Returns:
            (M,) uint32, 0 = no object (noise), 1..K = object.
        """
        ...


@dataclass(frozen=True)
class SegmentationConfig:
    """Locally convex clustering, see the module docstring."""

    cluster_radius: float = 0.006  # points closer than this (heights scaled) are connected [m]
    z_scale: float = 0.25  # heights are multiplied by this for the radius graph [-]
    normal_neighbours: int = 20  # points in each normal's PCA
    concave_tolerance: float = 0.0007  # an edge is concave above this height over the plane [m]
    concave_angle: float = math.radians(5.0)  # ... or above this angle over the plane [rad]
    crease_angle: float = math.radians(30.0)  # normals further apart need a strictly convex edge
    min_cluster_points: int = 15  # smaller components join a neighbour or are noise
    attach_radius: float = 0.015  # small components join a large one this close (scaled) [m]
    voxel_size: float = 0.002  # one point per voxel is segmented, the rest copy its label [m]

    def __post_init__(self) -> None:
        for name in ("cluster_radius", "concave_tolerance", "attach_radius", "voxel_size"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be finite and > 0 [m], got {value}")
        if not 0 < self.z_scale <= 1:
            raise ValueError(f"z_scale must lie in (0, 1], got {self.z_scale}")
        if not 0 <= self.concave_angle < math.pi / 2:
            raise ValueError(f"concave_angle must lie in [0, pi/2) [rad], got "
                             f"{self.concave_angle}")
        if not 0 < self.crease_angle < math.pi:
            raise ValueError(f"crease_angle must lie in (0, pi) [rad], got {self.crease_angle}")
        if self.normal_neighbours < 3:
            raise ValueError(f"normal_neighbours must be >= 3, got {self.normal_neighbours}")
        if self.min_cluster_points < 1:
            raise ValueError(f"min_cluster_points must be >= 1, got {self.min_cluster_points}")


def estimate_normals(points: np.ndarray, neighbours: int, viewpoint: np.ndarray) -> np.ndarray:
    """Unit normals by PCA of each point's nearest neighbours, oriented towards ``viewpoint``.

    Args:
        points: (M, 3) float64, base frame [m], M >= 1.
        neighbours: points per PCA (capped at M).
        viewpoint: (3,) float64, base frame [m], the camera position.

    Returns:
        (M, 3) float64 [-] unit normals, base frame, with n . (viewpoint - p) >= 0.
    """
    _, nearest = cKDTree(points).query(points, k=min(neighbours, len(points)))
    local = points[np.reshape(nearest, (len(points), -1))]
    local = local - local.mean(axis=1, keepdims=True)
    normals = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))[1][:, :, 0]
    away = np.einsum("ij,ij->i", normals, viewpoint - points) < 0
    normals[away] *= -1.0
    return np.asarray(normals, dtype=np.float64)


def segment_cloud(points: np.ndarray, viewpoint: np.ndarray, config: SegmentationConfig
                  ) -> np.ndarray:
    """Instance labels of a table-free cloud by locally convex clustering (module docstring).

    Args:
        points: (M, 3) float, base frame [m], table removed, finite.
        viewpoint: (3,) float, base frame [m], where the camera was (a rough position is enough:
            it only orients the normals).
        config: clustering settings.

    Returns:
        (M,) uint32, 0 = noise, 1..K = objects, numbered by their first point.

    Raises:
        ValueError: if ``points`` is not (M, 3) and finite, or ``viewpoint`` not 3 finite numbers.
    """
    points = np.asarray(points, dtype=np.float64)
    viewpoint = np.asarray(viewpoint, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or not np.isfinite(points).all():
        raise ValueError(f"points: expected finite (M, 3), got shape {points.shape}")
    if viewpoint.shape != (3,) or not np.isfinite(viewpoint).all():
        raise ValueError(f"viewpoint: expected 3 finite numbers [m], got {viewpoint}")
    if not len(points):
        return np.zeros(0, dtype=np.uint32)
    # A cloud resampled up from few points holds near-copies (midpoints), whose normals would be
    # noise; one representative per voxel is segmented and its voxel's points copy its label.
    _, representative, voxel_of = np.unique(np.floor(points / config.voxel_size), axis=0,
                                            return_index=True, return_inverse=True)
    return _segment_unique(points[representative], viewpoint, config)[voxel_of.reshape(-1)]


def _segment_unique(points: np.ndarray, viewpoint: np.ndarray, config: SegmentationConfig
                    ) -> np.ndarray:
    """Steps 1-4 of the module docstring on (M, 3) float64 points [m] without near-copies."""
    normals = estimate_normals(points, config.normal_neighbours, viewpoint)
    scaled = points * [1.0, 1.0, config.z_scale]
    pairs = cKDTree(scaled).query_pairs(config.cluster_radius, output_type="ndarray")
    first, second = pairs[:, 0], pairs[:, 1]
    step = points[second] - points[first]
    tolerance = np.maximum(config.concave_tolerance,
                           np.linalg.norm(step, axis=1) * math.sin(config.concave_angle))
    rise = np.maximum(np.einsum("ij,ij->i", step, normals[first]),
                      np.einsum("ij,ij->i", -step, normals[second]))
    aligned = np.einsum("ij,ij->i", normals[first], normals[second]) \
        >= math.cos(config.crease_angle)
    convex = (rise <= tolerance) & (aligned | (rise <= -config.concave_tolerance))
    graph = coo_matrix((np.ones(int(convex.sum())), (first[convex], second[convex])),
                       shape=(len(points), len(points)))
    _, component = connected_components(graph, directed=False)
    large = np.bincount(component)[component] >= config.min_cluster_points
    labels = np.zeros(len(points), dtype=np.int64)
    if not large.any():
        return labels.astype(np.uint32)
    # Number the large components by their first point.
    _, first_point, inverse = np.unique(component[large], return_index=True,
                                        return_inverse=True)
    labels[large] = np.argsort(np.argsort(first_point))[inverse] + 1
    if not large.all():
        distance, nearest = cKDTree(scaled[large]).query(scaled[~large])
        labels[~large] = np.where(distance <= config.attach_radius, labels[large][nearest], 0)
    return labels.astype(np.uint32)


@dataclass(frozen=True, eq=False)
class GeometricSegmenter:
    """:class:`Segmenter` without training, for a fixed camera position: :func:`segment_cloud`,
    then segments that one superquadric fits badly are joined or split
    (:func:`~sqpd_core.perception.splitting.join_pieces`,
    :func:`~sqpd_core.perception.splitting.split_merged`).

    Attributes:
        config: clustering settings.
        viewpoint: (3,) float64, base frame [m], the camera position of the captures.
        table_z: table height [m] the objects rest on (base frame).
        split: when segments are joined or split.
        fit: the superquadric fit that judges them.
        seed: seeds the join / split draws, the same for every cloud.
    """

    config: SegmentationConfig
    viewpoint: np.ndarray
    table_z: float = CellGeometry.table_z
    split: SplitConfig = field(default_factory=SplitConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    seed: int = 0

    def segment(self, points: np.ndarray) -> np.ndarray:
        """(M,) uint32 labels of (M, 3) base-frame points [m] (0 = none, 1..K by first point)."""
        rng = np.random.default_rng(self.seed)
        labels = join_pieces(points, segment_cloud(points, self.viewpoint, self.config),
                             self.table_z, self.fit, self.split, rng)
        return split_merged(points, labels, self.table_z, self.fit, self.split, rng)
