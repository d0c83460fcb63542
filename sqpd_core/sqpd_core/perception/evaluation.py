"""Scoring perception against the simulator's ground truth: one scene at a time, then a summary.

Used by ``sqpd eval perception`` (sim_bridge renders the scenes; this module never sees the
simulator). Per scene:

- **Segmentation**: :func:`~sqpd_core.perception.metrics.segmentation_score` of the predicted
  labels against the true labels of the same 2048 points (mIoU, object count).
- **Recognition**: fitted superquadrics are matched to true objects by the Hungarian assignment
  of their xy distances, pairs further apart than ``match_radius`` left unmatched (a missed or a
  spurious object). For each matched pair: position error [m]; symmetry-aware orientation error
  [deg] (:func:`~sqpd_core.superquadrics.symmetry.symmetric_rotation_error` with the true
  shape's symmetries, after the fitted body axes are relabelled to the true axes they are most
  parallel to — a box fitted as standing on another face is the same box); mean per-axis size
  error [m] (:func:`~sqpd_core.perception.metrics.size_error`); the Chamfer distance between
  ``surface_points`` points sampled on the fitted superquadric and on the *true* object surface
  (an exact box or cylinder, not its superquadric approximation) [m].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from sqpd_core.data.objects import ShapeClass
from sqpd_core.perception.fitting import FittedSuperquadric
from sqpd_core.perception.metrics import (
    chamfer_distance,
    position_error,
    segmentation_score,
    size_error,
)
from sqpd_core.superquadrics.sampling import sample_surface
from sqpd_core.superquadrics.symmetry import shape_symmetry, symmetric_rotation_error


@dataclass(frozen=True)
class ScoreConfig:
    """How a scene's recognition is matched and measured."""

    match_radius: float = 0.05  # a fit further (xy) from every true object is spurious [m]
    surface_points: int = 1000  # points per surface in the Chamfer distance

    def __post_init__(self) -> None:
        if not (self.match_radius > 0 and math.isfinite(self.match_radius)):
            raise ValueError(f"match_radius must be finite and > 0 [m], got {self.match_radius}")
        if self.surface_points < 10:
            raise ValueError(f"surface_points must be >= 10, got {self.surface_points}")


@dataclass(frozen=True, eq=False)
class TrueObject:
    """One object as the simulator has it.

    Attributes:
        shape_class: box or cylinder (cylinder axis = body z).
        pose: (4, 4) float64, body frame in the base frame.
        half_extents: (3,) float64 [m] along the body axes (cylinder: r, r, h/2).
        e1, e2: the exponents of its superquadric description (for its symmetries).
    """

    shape_class: ShapeClass
    pose: np.ndarray
    half_extents: np.ndarray
    e1: float
    e2: float


@dataclass(frozen=True, eq=False)
class SceneScore:
    """Perception of one scene against its ground truth.

    Attributes:
        miou: segmentation mIoU [-].
        count_correct: predicted object count == true count.
        num_true: objects in the scene.
        num_matched: true objects with a matched fit.
        errors: (num_matched, 4) float64: position [m], symmetry-aware orientation [deg], mean
            size error [m], Chamfer distance [m] per matched object.
    """

    miou: float
    count_correct: bool
    num_true: int
    num_matched: int
    errors: np.ndarray


def sample_object_surface(obj: TrueObject, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, 3) float64 points uniform over the true object's surface, base frame [m].

    A box: each face by its area. A cylinder (axis body z): side and caps by their areas.
    """
    a = np.asarray(obj.half_extents, dtype=np.float64)
    if obj.shape_class is ShapeClass.BOX:
        areas = np.array([a[1] * a[2], a[0] * a[2], a[0] * a[1]] * 2)
        face = rng.choice(6, size=count, p=areas / areas.sum())
        body = rng.uniform(-1.0, 1.0, size=(count, 3)) * a
        axis = face % 3
        body[np.arange(count), axis] = np.where(face < 3, 1.0, -1.0) * a[axis]
    else:
        radius, half_height = a[0], a[2]
        side, cap = 2 * math.pi * radius * 2 * half_height, math.pi * radius ** 2
        part = rng.choice(3, size=count, p=np.array([side, cap, cap]) / (side + 2 * cap))
        angle = rng.uniform(0.0, 2 * math.pi, size=count)
        r = np.where(part == 0, radius, radius * np.sqrt(rng.uniform(size=count)))
        z = np.where(part == 0, rng.uniform(-half_height, half_height, size=count),
                     np.where(part == 1, half_height, -half_height))
        body = np.column_stack([r * np.cos(angle), r * np.sin(angle), z])
    return np.asarray(body @ obj.pose[:3, :3].T + obj.pose[:3, 3], dtype=np.float64)


def aligned_rotation(r_fit: np.ndarray, r_true: np.ndarray) -> np.ndarray:
    """(3, 3) float64: ``r_fit`` with its axes relabelled (signed permutation, det +1) to the
    true axes they are most parallel to (the fitted shape is unchanged by the relabelling)."""
    alignment = r_fit.T @ r_true  # [i, j] = fitted axis i . true axis j
    rows, cols = linear_sum_assignment(np.abs(alignment), maximize=True)
    permutation = np.zeros((3, 3))
    permutation[rows, cols] = np.sign(alignment[rows, cols]) + (alignment[rows, cols] == 0)
    if np.linalg.det(permutation) < 0:  # flip the least parallel axis to stay a rotation
        worst = cols[np.argmin(np.abs(alignment[rows, cols]))]
        permutation[:, worst] *= -1
    return np.asarray(r_fit @ permutation, dtype=np.float64)


def match_fits(fits: Sequence[FittedSuperquadric], truth: Sequence[TrueObject],
               radius: float) -> list[tuple[int, int]]:
    """(fit index, true index) pairs by minimum total xy distance, each within ``radius`` [m]."""
    if not fits or not truth:
        return []
    fit_xy = np.array([f.pose[:2, 3] for f in fits])
    true_xy = np.array([t.pose[:2, 3] for t in truth])
    distance = np.linalg.norm(fit_xy[:, None] - true_xy[None], axis=-1)
    rows, cols = linear_sum_assignment(distance)
    return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if distance[r, c] <= radius]


def object_errors(fit: FittedSuperquadric, obj: TrueObject, config: ScoreConfig,
                  rng: np.random.Generator) -> np.ndarray:
    """(4,) float64: position [m], symmetry-aware orientation [deg], mean size error [m],
    Chamfer distance [m] of one fit against its true object (module docstring)."""
    symmetry = shape_symmetry(obj.half_extents, obj.e1, obj.e2)
    rotation = aligned_rotation(fit.pose[:3, :3], obj.pose[:3, :3])
    fitted_surface = sample_surface(fit.sizes, fit.e1, fit.e2, config.surface_points, rng,
                                    pose=fit.pose)
    return np.array([
        position_error(fit.pose, obj.pose),
        float(symmetric_rotation_error(obj.pose[:3, :3], rotation, symmetry)),
        float(size_error(fit.pose, fit.sizes, obj.pose, obj.half_extents).mean()),
        chamfer_distance(fitted_surface,
                         sample_object_surface(obj, config.surface_points, rng)),
    ])


def score_scene(true_labels: np.ndarray, predicted_labels: np.ndarray,
                fits: Sequence[FittedSuperquadric], truth: Sequence[TrueObject],
                config: ScoreConfig, rng: np.random.Generator) -> SceneScore:
    """Score one scene's segmentation and recognition (module docstring).

    Args:
        true_labels, predicted_labels: (M,) int labels of the same scene points (0 = none).
        fits: the recognised objects.
        truth: the scene's objects.
        config: matching and measuring settings.
        rng: draws the surface samples of the Chamfer distances.
    """
    segmentation = segmentation_score(true_labels, predicted_labels)
    pairs = match_fits(fits, truth, config.match_radius)
    errors = np.array([object_errors(fits[f], truth[t], config, rng) for f, t in pairs])
    return SceneScore(miou=segmentation.miou, count_correct=segmentation.count_correct,
                      num_true=len(truth), num_matched=len(pairs),
                      errors=errors.reshape(-1, 4))


def summarise(scores: Sequence[SceneScore]) -> dict[str, dict[str, float]]:
    """The figures of ``sqpd eval perception`` for one path: segmentation (mIoU, count
    accuracy) and recognition (means over matched objects in cm / deg, and the fraction of true
    objects matched)."""
    if not scores:
        raise ValueError("summarise needs at least one scene")
    errors = np.concatenate([s.errors for s in scores])
    mean = errors.mean(axis=0) if len(errors) else np.full(4, math.nan)
    median = np.median(errors, axis=0) if len(errors) else np.full(4, math.nan)
    return {
        "segmentation": {
            "miou": float(np.mean([s.miou for s in scores])),
            "count_accuracy": float(np.mean([s.count_correct for s in scores])),
        },
        "recognition": {
            "pos_err_cm": float(100 * mean[0]),
            "rot_sym_err_deg": float(mean[1]),
            "size_err_cm": float(100 * mean[2]),
            "chamfer_cm": float(100 * mean[3]),
            "pos_err_cm_median": float(100 * median[0]),
            "rot_sym_err_deg_median": float(median[1]),
            "chamfer_cm_median": float(100 * median[3]),
            "matched_fraction": float(sum(s.num_matched for s in scores)
                                      / max(sum(s.num_true for s in scores), 1)),
        },
    }
