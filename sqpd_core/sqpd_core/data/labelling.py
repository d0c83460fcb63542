"""Labelling recorded pushes without ground truth: each object's pose after the push by
registering its recognised shape to the camera cloud seen after the push.

Appendix E.3 re-trains SQPD-Net on real-robot pushes, whose after-push poses the authors
labelled by hand. Here they are labelled automatically, one push at a time, from

* the objects recognised before the push (:class:`~sqpd_core.perception.fitting.
  FittedSuperquadric`: the shape, and the pose the label is relative to), and
* the table-free cloud after the push, its segmentation and the objects recognised in it (any
  perception path: :func:`~sqpd_core.perception.paths.perception_path`).

Method (:func:`label_push`):

1. **Segments and fits.** The after fits are paired with the after segments by the Hungarian
   assignment that maximises the segment points each fit explains (within ``coarse_distance``
   of its surface, or inside it): the recognisers skip segments that are too small, so the fit
   index alone does not name its segment.
2. **Association.** Before object ``i`` and after fit ``j`` cost ``d_xy(i, j) + shape_weight *
   |sort(a_i) - sort(a_j)|_1`` [m], plus ``class_penalty`` when the classes differ; a pair whose
   centres are further than ``max_association_distance`` apart or whose sorted half-extents
   differ by more than ``max_shape_mismatch`` is not allowed. The Hungarian assignment
   (``scipy.optimize.linear_sum_assignment``) of the allowed pairs gives each before object at
   most one fit. A pair is *ambiguous* (no label) when giving the object another fit instead, or
   swapping fits with another object, costs less than ``ambiguity_margin`` more.
3. **Registration.** The before object's superquadric (its sizes, e1, e2: a push does not change
   the shape) sampled densely with its analytic normals in its body frame is the ICP target; the
   matched segment's observed points are the source (fewer than ``min_points``: no label).
   Registering the partial view to the full
   model gives every observed point a true counterpart on the model (the reverse would pull the
   hidden back of the model towards the visible points). open3d's ``registration_icp`` runs
   point-to-plane: the model's normals are exact, the observed points may slide along the
   model's faces instead of being held to the nearest of its discrete samples, and it converges
   in a few iterations. Two passes: ``coarse_distance``, then ``correspondence_distance`` as
   the maximum correspondence distance (the recognised centre after the push may be off by more
   than the fine one). ICP estimates the body-from-base transform; the label is its inverse.
   Initial guesses: the matched fit's centre at the before object's height with the fit's yaw
   plus ``k pi/2``, ``k = 0..3``, for a box (recognition may order the box's axes differently
   after the push), and the before yaw for a round cylinder.
4. **Choice.** The best result by fitness, then RMSE; among the results within ``tie_fitness``
   and ``tie_rmse`` of it (the turns of a symmetric box fit alike) the one turned least from
   the before pose (a push rarely turns an object by more than 45 deg). A fitness below
   ``min_fitness`` gives no label.
5. **Upright projection.** The object *toppled* (no label: its resting face, hence its upright
   shape, changed) when the result is tilted more than ``max_tilt`` from upright or when the
   recognised half-height after the push differs from the one before by more than
   ``max_height_change`` (a box fallen on another face fits its upright model almost as well).
   Otherwise the label keeps the result's xy and yaw (of its body x axis) and sits on the
   table: body z vertical, centre height ``table_z + a3``. A round cylinder keeps its before
   yaw, since its spin is not observable.
6. **Overlap.** More than ``max_intrusions`` points of *other* segments deeper than
   ``intrusion_depth`` inside the labelled model give no label: the model was placed on a
   piece of a neighbour (a split or merged segmentation), not on this object.

Assumptions: the objects stay upright on the table plane (as :mod:`~sqpd_core.perception.
fitting` assumes); the shape is the one recognised before the push; an object moves less than
``max_association_distance`` in one push (SQPD-Net pushes are 10 cm long).

Frames and units: every pose is a (4, 4) float64 rigid transform of a superquadric body frame in
the robot base frame (z up), lengths in metres; every point set is (M, 3) float base frame [m].

Evaluation (:func:`label_errors`, :func:`summarise_label_errors`) compares labels with reference
poses in the *same body frame* as the labels: in simulation :func:`carried_reference` moves the
recognised before pose by the true motion of the object, so the error is that of the labelling
alone, not of the recognition before the push (the tuple's ``poses_before`` are those
recognised poses, so this is the error of the motion a tuple would teach).

Measured by ``python -m pytest -s tests/unit/test_labelling.py -k simulated`` (simulated cell,
6 seeded scenes of 2-3 known objects, one :func:`sim_bridge.push.execute_push` each, geometric
perception path before and after, default :class:`LabelConfig`): 13 of the 14 recognised
objects labelled (all 7 that moved more than 1 cm), position error median 0.09 cm / p90
0.23 cm, symmetry-aware orientation error median 0.01 deg / p90 0.44 deg; the before poses (no
motion) are 6.6 cm off (median) for the objects that moved.

Randomness: ``rng`` draws the model samples. open3d's ICP sums in parallel threads, so repeated
runs on the same inputs differ by up to ~0.04 mm (measured on 20 of those scenes); with
``open3d.utility.set_max_threads(1)`` (a process-wide setting, left to the caller) they are
identical.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from sqpd_core.geometry import invert_pose, rot_z
from sqpd_core.perception.fitting import FittedSuperquadric
from sqpd_core.superquadrics.functions import signed_radial_distance
from sqpd_core.superquadrics.sampling import sample_surface_normals
from sqpd_core.superquadrics.symmetry import shape_symmetry, symmetric_rotation_error

__all__ = [
    "LabelConfig",
    "ObjectLabel",
    "PushLabel",
    "carried_reference",
    "label_errors",
    "label_push",
    "summarise_label_errors",
]

FloatArray = NDArray[np.float64]

#: Reasons an object gets no label (:attr:`ObjectLabel.reason`).
UNMATCHED = "unmatched"
AMBIGUOUS = "ambiguous"
TOO_FEW_POINTS = "too few points"
LOW_FITNESS = "low fitness"
TOPPLED = "toppled"
OVERLAP = "overlap"


@dataclass(frozen=True)
class LabelConfig:
    """Association, registration and acceptance of :func:`label_push`, base frame (z up)."""

    max_association_distance: float = 0.15  # furthest xy move of an object centre [m]
    shape_weight: float = 1.0  # cost per metre of sorted half-extent mismatch (L1) [m/m]
    class_penalty: float = 0.05  # cost of a box paired with a cylinder [m]
    max_shape_mismatch: float = 0.04  # largest allowed sorted half-extent mismatch (L1) [m]
    ambiguity_margin: float = 0.005  # an alternative pairing this close in cost: ambiguous [m]
    min_points: int = 30  # fewest segment points that are registered
    coarse_distance: float = 0.03  # ICP max correspondence distance, first pass [m]
    correspondence_distance: float = 0.01  # ICP max correspondence distance, second pass [m]
    iterations: int = 30  # ICP iterations per initial guess
    model_points: int = 4000  # model surface samples
    min_fitness: float = 0.95  # fewest segment points with a correspondence (fraction) [-]
    tie_fitness: float = 0.02  # results this close in fitness to the best tie ... [-]
    tie_rmse: float = 0.0005  # ... when also this close in RMSE [m]
    max_tilt: float = math.radians(20.0)  # tilt from upright above which it toppled [rad]
    max_height_change: float = 0.01  # recognised half-height change beyond which it toppled [m]
    intrusion_depth: float = 0.01  # a point this deep inside the labelled model intrudes [m]
    max_intrusions: int = 10  # most intruding points of other segments [-]

    def __post_init__(self) -> None:
        for name in ("max_association_distance", "shape_weight", "max_shape_mismatch",
                     "coarse_distance", "correspondence_distance", "max_tilt",
                     "max_height_change", "intrusion_depth"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        for name in ("class_penalty", "ambiguity_margin", "tie_fitness", "tie_rmse"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if self.max_tilt >= math.pi / 2:
            raise ValueError(f"max_tilt must be below pi/2 [rad], got {self.max_tilt}")
        if not 0 < self.min_fitness <= 1:
            raise ValueError(f"min_fitness must lie in (0, 1], got {self.min_fitness}")
        if self.max_intrusions < 0:
            raise ValueError(f"max_intrusions must be >= 0, got {self.max_intrusions}")
        for name in ("min_points", "iterations", "model_points"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


@dataclass(frozen=True, eq=False)
class ObjectLabel:
    """The label of one object recognised before the push.

    Attributes:
        pose_after: (4, 4) float64 body frame (of the before object) in the base frame after the
            push, upright on the table; None when not labelled.
        fitness: fraction of the segment's points within ``correspondence_distance`` of the
            registered model [-]; NaN when not registered.
        rmse: RMS distance of those points to the model [m]; NaN when not registered.
        segment: the after-push segment label it was matched to (0 = none).
        reason: why there is no label ('' when labelled), starting with one of
            ``unmatched``, ``ambiguous``, ``too few points``, ``low fitness``, ``toppled``,
            ``overlap``.
    """

    pose_after: FloatArray | None
    fitness: float
    rmse: float
    segment: int
    reason: str


@dataclass(frozen=True, eq=False)
class PushLabel:
    """Labels of every object recognised before one push, in the order of the before objects."""

    objects: tuple[ObjectLabel, ...]

    @property
    def complete(self) -> bool:
        """Every object has a label."""
        return all(o.pose_after is not None for o in self.objects)

    @property
    def poses_after(self) -> list[FloatArray | None]:
        """Per object the (4, 4) float64 pose after the push, or None."""
        return [o.pose_after for o in self.objects]


def _sorted_sizes(fit: FittedSuperquadric) -> FloatArray:
    return np.sort(np.asarray(fit.sizes, dtype=np.float64))


def _round_about_z(fit: FittedSuperquadric) -> bool:
    """Every turn about body z leaves the shape unchanged (an upright round cylinder)."""
    return 2 in shape_symmetry(fit.sizes, fit.e1, fit.e2).continuous_axes


def _pair_fits_with_segments(points: FloatArray, labels: NDArray[np.int64],
                             fits: Sequence[FittedSuperquadric], distance: float) -> list[int]:
    """Per fit the segment label it was fitted to (0 = none): the Hungarian assignment that
    maximises the number of segment points within ``distance`` [m] of (or inside) the fit's
    surface, over the K fits and S segments; a fit explaining no point of its segment gets 0."""
    segments = np.unique(labels[labels > 0])
    paired = [0] * len(fits)
    if not len(fits) or not len(segments):
        return paired
    explained = np.zeros((len(fits), len(segments)))  # (K, S) point counts
    for j, f in enumerate(fits):
        near = signed_radial_distance(points, f.sizes, f.e1, f.e2, f.pose) <= distance
        explained[j] = [np.count_nonzero(near[labels == s]) for s in segments]
    for row, col in zip(*linear_sum_assignment(explained, maximize=True), strict=True):
        if explained[row, col] > 0:
            paired[int(row)] = int(segments[col])
    return paired


def _association_cost(before: Sequence[FittedSuperquadric], after: Sequence[FittedSuperquadric],
                      config: LabelConfig) -> tuple[FloatArray, NDArray[np.bool_]]:
    """(N, K) float64 cost [m] of before object i taking after fit j, and (N, K) bool allowed."""
    xy_before = np.stack([b.pose[:2, 3] for b in before])
    xy_after = np.stack([a.pose[:2, 3] for a in after])
    distance = np.linalg.norm(xy_before[:, None] - xy_after[None], axis=-1)
    mismatch = np.abs(np.stack([_sorted_sizes(b) for b in before])[:, None]
                      - np.stack([_sorted_sizes(a) for a in after])[None]).sum(axis=-1)
    classes_differ = (np.array([b.shape_class for b in before])[:, None]
                      != np.array([a.shape_class for a in after])[None])
    cost = distance + config.shape_weight * mismatch + config.class_penalty * classes_differ
    allowed = (distance <= config.max_association_distance) & (
        mismatch <= config.max_shape_mismatch)
    return cost, allowed


def _associate(before: Sequence[FittedSuperquadric], after: Sequence[FittedSuperquadric],
               config: LabelConfig) -> list[tuple[int, str]]:
    """Per before object (its after fit index or -1, the reason when -1)."""
    result = [(-1, f"{UNMATCHED}: no recognised object after the push within "
                   f"{config.max_association_distance} m of a similar shape")] * len(before)
    if not before or not after:
        return result
    cost, allowed = _association_cost(before, after, config)
    forbidden = float(cost[allowed].max() + 1.0) if allowed.any() else 1.0
    masked = np.where(allowed, cost, forbidden * 10.0)
    rows, cols = linear_sum_assignment(masked)
    assigned = {int(r): int(c) for r, c in zip(rows, cols, strict=True) if allowed[r, c]}
    taken = set(assigned.values())
    for i, j in assigned.items():
        alternatives = [cost[i, k] - cost[i, j] for k in range(len(after))
                        if k != j and k not in taken and allowed[i, k]]
        alternatives += [cost[i, assigned[m]] + cost[m, j] - cost[i, j] - cost[m, assigned[m]]
                         for m in assigned if m != i and allowed[i, assigned[m]]
                         and allowed[m, j]]
        alternatives += [cost[m, j] - cost[i, j] for m in range(len(before))
                         if m not in assigned and allowed[m, j]]
        if alternatives and min(alternatives) < config.ambiguity_margin:
            result[i] = (-1, f"{AMBIGUOUS}: another pairing costs "
                             f"{min(alternatives) * 1000:.1f} mm more (< "
                             f"{config.ambiguity_margin * 1000:.1f} mm)")
        else:
            result[i] = (j, "")
    return result


def _rotation_angle(r_a: FloatArray, r_b: FloatArray) -> float:
    """Geodesic angle [rad] between two (3, 3) rotations."""
    cosine = (np.trace(r_a.T @ r_b) - 1.0) / 2.0
    return float(np.arccos(np.clip(cosine, -1.0, 1.0)))


def _initial_poses(obj: FittedSuperquadric, fit: FittedSuperquadric,
                   table_z: float) -> list[FloatArray]:
    """(4, 4) float64 initial body poses (module docstring, step 3)."""
    if _round_about_z(obj):
        yaws = [float(np.arctan2(obj.pose[1, 0], obj.pose[0, 0]))]
    else:
        fit_yaw = float(np.arctan2(fit.pose[1, 0], fit.pose[0, 0]))
        yaws = [fit_yaw + k * math.pi / 2 for k in range(4)]
    poses = []
    for yaw in yaws:
        pose = np.eye(4)
        pose[:3, :3] = rot_z(yaw)
        pose[:3, 3] = (fit.pose[0, 3], fit.pose[1, 3], table_z + float(obj.sizes[2]))
        poses.append(pose)
    return poses


def _register(model: FloatArray, normals: FloatArray, reference: FloatArray, segment: FloatArray,
              initial: Sequence[FloatArray],
              config: LabelConfig) -> tuple[FloatArray, float, float]:
    """Best registered (4, 4) body pose, its fitness [-] and RMSE [m] (steps 3 and 4).

    Args:
        model, normals: (P, 3) float64 model surface points [m] and unit normals, body frame.
        reference: (3, 3) float64 the before orientation (the tie-break).
        segment: (S, 3) float64 observed points [m], base frame.
        initial: (4, 4) float64 initial body poses in the base frame.
        config: ICP and tie settings.
    """
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model))
    target.normals = o3d.utility.Vector3dVector(normals)
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(segment))
    estimation = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    criteria = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=config.iterations)
    results = []
    for pose in initial:
        coarse = o3d.pipelines.registration.registration_icp(
            source, target, config.coarse_distance, invert_pose(pose), estimation, criteria)
        icp = o3d.pipelines.registration.registration_icp(
            source, target, config.correspondence_distance, coarse.transformation, estimation,
            criteria)
        results.append((invert_pose(np.asarray(icp.transformation)), float(icp.fitness),
                        float(icp.inlier_rmse)))
    best_fitness = max(r[1] for r in results)
    best_rmse = min(r[2] for r in results if r[1] == best_fitness)
    ties = [r for r in results if r[1] >= best_fitness - config.tie_fitness
            and r[2] <= best_rmse + config.tie_rmse]
    return min(ties, key=lambda r: _rotation_angle(reference, r[0][:3, :3]))


def _upright(obj: FittedSuperquadric, pose: FloatArray, table_z: float) -> FloatArray:
    """(4, 4) float64: ``pose`` turned upright about its xy position, resting on the table."""
    yaw = float(np.arctan2(pose[1, 0], pose[0, 0]))
    if _round_about_z(obj):
        yaw = float(np.arctan2(obj.pose[1, 0], obj.pose[0, 0]))
    upright = np.eye(4)
    upright[:3, :3] = rot_z(yaw)
    upright[:3, 3] = (pose[0, 3], pose[1, 3], table_z + float(obj.sizes[2]))
    return upright


def label_push(before: Sequence[FittedSuperquadric], after_points: np.ndarray,
               after_labels: np.ndarray, after_fits: Sequence[FittedSuperquadric],
               table_z: float, config: LabelConfig, rng: np.random.Generator) -> PushLabel:
    """Label the pose of every before object after one push (module docstring).

    Args:
        before: the N objects recognised before the push (upright body poses in the base frame).
        after_points: (M, 3) float, the table-free cloud after the push, base frame [m].
        after_labels: (M,) int, its segmentation (0 = no object, 1..S = segments).
        after_fits: the objects recognised in that segmentation (one per segment, at most).
        table_z: table height [m], base frame.
        config: association, registration and acceptance settings.
        rng: draws the model surface samples.

    Returns:
        One :class:`ObjectLabel` per before object, in the same order.
    """
    points = np.asarray(after_points, dtype=np.float64)
    labels = np.asarray(after_labels).astype(np.int64)
    if points.ndim != 2 or points.shape[1] != 3 or labels.shape != (len(points),):
        raise ValueError(f"after_points/after_labels: expected (M, 3)/(M,), got "
                         f"{points.shape}/{labels.shape}")
    if not math.isfinite(table_z):
        raise ValueError(f"table_z must be finite [m], got {table_z}")
    fit_segments = _pair_fits_with_segments(points, labels, after_fits,
                                            config.coarse_distance)
    usable = [j for j, s in enumerate(fit_segments) if s > 0]
    association = _associate(before, [after_fits[j] for j in usable], config)
    out = []
    for obj, (k, reason) in zip(before, association, strict=True):
        if k < 0:
            out.append(ObjectLabel(None, math.nan, math.nan, 0, reason))
            continue
        fit, segment_label = after_fits[usable[k]], fit_segments[usable[k]]
        segment = points[labels == segment_label]
        if len(segment) < config.min_points:
            out.append(ObjectLabel(None, math.nan, math.nan, segment_label,
                                   f"{TOO_FEW_POINTS}: {len(segment)} < {config.min_points}"))
            continue
        model, normals = sample_surface_normals(obj.sizes, obj.e1, obj.e2, config.model_points,
                                                rng)
        pose, fitness, rmse = _register(model, normals, obj.pose[:3, :3], segment,
                                        _initial_poses(obj, fit, table_z), config)
        tilt = float(np.arccos(np.clip(pose[2, 2], -1.0, 1.0)))
        upright = _upright(obj, pose, table_z)
        others = points[(labels != segment_label) & (labels > 0)]
        intrusions = int(np.count_nonzero(
            signed_radial_distance(others, obj.sizes, obj.e1, obj.e2, upright)
            < -config.intrusion_depth)) if len(others) else 0
        label = None
        if fitness < config.min_fitness:
            reason = f"{LOW_FITNESS}: {fitness:.2f} < {config.min_fitness:.2f}"
        elif tilt > config.max_tilt:
            reason = f"{TOPPLED}: tilt {math.degrees(tilt):.0f} deg"
        elif abs(float(fit.sizes[2] - obj.sizes[2])) > config.max_height_change:
            reason = (f"{TOPPLED}: recognised half-height {float(fit.sizes[2]):.3f} m, "
                      f"{float(obj.sizes[2]):.3f} m before")
        elif intrusions > config.max_intrusions:
            reason = (f"{OVERLAP}: {intrusions} points of other segments inside it "
                      f"(> {config.max_intrusions})")
        else:
            label, reason = upright, ""
        out.append(ObjectLabel(label, fitness, rmse, segment_label, reason))
    return PushLabel(tuple(out))


def carried_reference(true_before: np.ndarray, true_after: np.ndarray,
                      fitted_before: np.ndarray) -> FloatArray:
    """(N, 4, 4) float64 reference labels: the recognised before poses moved by the true motion,
    ``T_after T_before^-1 F_before``, base frame.

    Args:
        true_before, true_after: (N, 4, 4) float64 true object poses before / after the push.
        fitted_before: (N, 4, 4) float64 the recognised poses before the push of the same
            objects (the body frames the labels are in).
    """
    return np.asarray(true_after @ invert_pose(true_before) @ fitted_before, dtype=np.float64)


def label_errors(labelled: Sequence[np.ndarray | None], reference: np.ndarray, sizes: np.ndarray,
                 e1: np.ndarray, e2: np.ndarray) -> dict[str, FloatArray | NDArray[np.bool_]]:
    """Per-object errors of labels against reference poses in the same body frames.

    Args:
        labelled: N labels, each a (4, 4) float64 pose in the base frame or None.
        reference: (N, 4, 4) float64 reference poses (e.g. :func:`carried_reference`).
        sizes: (N, 3) float64 half-extents [m] of the labelled shapes (for their symmetries).
        e1, e2: (N,) float64 their exponents.

    Returns:
        ``labelled`` (N,) bool; ``position_cm`` (N,) float64 centre distance [cm] and
        ``orientation_deg`` (N,) float64 symmetry-aware orientation error [deg]
        (:func:`~sqpd_core.superquadrics.symmetry.symmetric_rotation_error`), NaN where not
        labelled.
    """
    n = len(labelled)
    if np.shape(reference) != (n, 4, 4) or np.shape(sizes) != (n, 3) or np.shape(e1) != (n,) \
            or np.shape(e2) != (n,):
        raise ValueError(f"expected {n} reference poses (N, 4, 4), sizes (N, 3), e1 and e2 "
                         f"(N,), got {np.shape(reference)}, {np.shape(sizes)}, {np.shape(e1)}, "
                         f"{np.shape(e2)}")
    mask = np.array([p is not None for p in labelled], dtype=bool)
    position = np.full(n, np.nan)
    orientation = np.full(n, np.nan)
    for i, pose in enumerate(labelled):
        if pose is None:
            continue
        pose = np.asarray(pose, dtype=np.float64)
        position[i] = 100.0 * float(np.linalg.norm(pose[:3, 3] - reference[i, :3, 3]))
        symmetry = shape_symmetry(sizes[i], float(e1[i]), float(e2[i]))
        orientation[i] = float(symmetric_rotation_error(reference[i, :3, :3], pose[:3, :3],
                                                        symmetry))
    return {"labelled": mask, "position_cm": position, "orientation_deg": orientation}


def summarise_label_errors(
        errors: Sequence[dict[str, FloatArray | NDArray[np.bool_]]]) -> dict[str, object]:
    """Totals over pushes (each a :func:`label_errors` result): ``count_labelled``,
    ``count_total``, and for ``position_cm`` and ``orientation_deg`` the ``mean``, ``median``
    and ``p90`` over the labelled objects (None when there are none)."""
    mask = np.concatenate([np.asarray(e["labelled"], dtype=bool) for e in errors]) \
        if errors else np.zeros(0, dtype=bool)
    summary: dict[str, object] = {"count_labelled": int(mask.sum()),
                                  "count_total": int(len(mask))}
    for key in ("position_cm", "orientation_deg"):
        values = (np.concatenate([np.asarray(e[key], dtype=np.float64) for e in errors])[mask]
                  if errors else np.zeros(0))
        summary[key] = ({"mean": float(values.mean()), "median": float(np.median(values)),
                         "p90": float(np.percentile(values, 90))} if len(values)
                        else {"mean": None, "median": None, "p90": None})
    return summary
