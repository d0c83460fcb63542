"""Point-cloud preprocessing: camera cloud -> workspace crop -> table removal -> 2048 points.

Follows appendix C.1: crop to the workspace box, remove the table by a
height threshold above the (known, calibrated) table plane, then resample to a fixed size.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import overload

import numpy as np
from scipy.spatial import cKDTree

from sqpd_core.cell import CellGeometry


@dataclass(frozen=True)
class PreprocessConfig:
    """Workspace crop and resampling, base frame."""

    geometry: CellGeometry = field(default_factory=CellGeometry)  # table height, workspace box
    table_margin: float = 0.002  # points below table_z + this count as table [m]
    num_points: int = 2048  # output size (appendix C.1)

    def __post_init__(self) -> None:
        if self.table_margin < 0:
            raise ValueError(f"table_margin must be >= 0 [m], got {self.table_margin}")
        if self.num_points < 1:
            raise ValueError(f"num_points must be >= 1, got {self.num_points}")


def workspace_mask(points: np.ndarray, config: PreprocessConfig) -> np.ndarray:
    """(M,) bool: finite points inside the workspace box and above the table margin.

    Args:
        points: (M, 3) float, base frame [m].
    """
    cell = config.geometry
    half = np.asarray(cell.workspace_size) / 2
    centre = np.asarray(cell.workspace_center)
    with np.errstate(invalid="ignore"):
        inside_xy = (np.abs(points[:, :2] - centre) <= half).all(axis=1)
        above = points[:, 2] >= cell.table_z + config.table_margin
        below = points[:, 2] <= cell.table_z + cell.workspace_height
    return inside_xy & above & below & np.isfinite(points).all(axis=1)


@overload
def resample(points: np.ndarray, labels: np.ndarray, num_points: int,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]: ...


@overload
def resample(points: np.ndarray, labels: None, num_points: int,
             rng: np.random.Generator) -> tuple[np.ndarray, None]: ...


def resample(points: np.ndarray, labels: np.ndarray | None, num_points: int,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
    """Resample a cloud to exactly ``num_points``.

    More points: a random subset without replacement. Fewer: repeatedly add the midpoint of a
    random point and its nearest neighbour (the new point takes the neighbour's label).

    Args:
        points: (M, 3) float, M >= 1. labels: (M,) or None.

    Returns:
        (num_points, 3) points of the same dtype and (num_points,) labels (or None).
    """
    m = len(points)
    if m == 0:
        raise ValueError("cannot resample an empty cloud")
    if m >= num_points:
        keep = np.sort(rng.choice(m, size=num_points, replace=False))
        return points[keep], None if labels is None else labels[keep]
    pts, lab = points, labels
    while len(pts) < num_points:
        count = min(num_points - len(pts), len(pts))
        seeds = rng.choice(len(pts), size=count, replace=False)
        if len(pts) == 1:
            neighbour = np.zeros(count, dtype=np.int64)
        else:
            _, nn = cKDTree(pts).query(pts[seeds], k=2)
            neighbour = nn[:, 1]
        pts = np.concatenate([pts, (pts[seeds] + pts[neighbour]) / 2])
        if lab is not None:
            lab = np.concatenate([lab, lab[neighbour]])
    return pts, lab


@overload
def preprocess_cloud(points: np.ndarray, labels: np.ndarray, config: PreprocessConfig,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]: ...


@overload
def preprocess_cloud(points: np.ndarray, labels: None, config: PreprocessConfig,
                     rng: np.random.Generator) -> tuple[np.ndarray, None]: ...


def preprocess_cloud(points: np.ndarray, labels: np.ndarray | None, config: PreprocessConfig,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
    """Crop to the workspace, remove the table, resample to ``config.num_points``.

    Args:
        points: (M, 3) float32, base frame [m]; NaN rows (invalid pixels) are dropped.
        labels: (M,) per-point labels carried along (e.g. the simulator's ground truth), or None.
        config: workspace and output size.
        rng: draws the resampling.

    Returns:
        (num_points, 3) float32 base frame points and their labels; raises ValueError if no point
        is left in the workspace.
    """
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points: expected (M, 3), got {points.shape}")
    keep = workspace_mask(points, config)
    if not keep.any():
        raise ValueError("no point of the cloud lies in the workspace above the table")
    return resample(points[keep].astype(np.float32), None if labels is None else labels[keep],
                    config.num_points, rng)
