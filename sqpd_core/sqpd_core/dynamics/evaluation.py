"""Dynamics errors of any backend on push tuples, and every backend on the same tuples.

Metrics (docs/ARCHITECTURE.md, "Metrics"): per object, moved or not,

* position error ``|dxy_pred - dxy_gt|`` [cm] of the object origin in the robot base frame, with
  ``dxy = xy_after - xy_before``;
* orientation error ``|wrap(dtheta_pred - dtheta_gt)|`` [deg] of the planar yaw (the yaw of
  ``C`` in ``T = C U``), with ``dtheta = yaw_after - yaw_before``;

* symmetry-aware orientation error [deg]: the smallest 3-D angle between the predicted and the
  true orientation after the push, up to the rotations that leave the object's shape unchanged
  (:mod:`sqpd_core.superquadrics.symmetry`: an upright round cylinder's spin, a box's 180 deg
  turns, its 90 deg turns where two extents are equal). Unlike the yaw error it also counts tilt;

mean and std, overall, by object count, for objects that moved and that did not, and by shape
class (box, cylinder). An object *moved* when its true displacement exceeds
:data:`MOVED_DISPLACEMENT_M` or its true symmetry-aware rotation exceeds
:data:`MOVED_ROTATION_DEG` (so a round cylinder spinning in place did not move). ``wrap`` maps an
angle to (-pi, pi] modulo 2 pi, so for an object at yaw 179 deg that turns +2 deg to -179 deg, a
prediction of -179 deg (a turn of +2 deg, or of -358 deg) has error 0 and the no-motion prediction
has error 2 deg.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray
from tqdm.auto import tqdm

from sqpd_core.data.dataset import PushTuple
from sqpd_core.data.objects import ShapeClass
from sqpd_core.dynamics.interface import DynamicsModel, ObjectSet, PushBatch
from sqpd_core.geometry import planar_frame, wrap_angle, yaw_of
from sqpd_core.superquadrics.symmetry import shape_symmetry, symmetric_rotation_error

__all__ = [
    "MOVED_DISPLACEMENT_M",
    "MOVED_ROTATION_DEG",
    "ObjectErrors",
    "evaluate_model",
    "evaluate_models",
    "object_errors",
    "RecognisedScene",
    "planar_yaw",
    "push_errors",
    "recognised_object_errors",
    "report_table",
    "symmetric_errors",
]

#: An object moved when its true planar displacement exceeds this [m] ...
MOVED_DISPLACEMENT_M: Final[float] = 0.005
#: ... or its true symmetry-aware rotation exceeds this [deg].
MOVED_ROTATION_DEG: Final[float] = 2.0


def planar_yaw(poses: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 4, 4) float64 poses, base frame -> (...) float64 yaw [rad] of their planar
    frames C (in (-pi, pi])."""
    return yaw_of(planar_frame(poses)[..., :3, :3])


def push_errors(
    before: NDArray[np.float64], after: NDArray[np.float64], predicted: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-object errors of predicted poses (the metrics of the module docstring).

    Args:
        before: (..., N, 4, 4) float64 object poses before the push, base frame.
        after: (..., N, 4, 4) float64 ground-truth poses after the push, base frame.
        predicted: (..., N, 4, 4) float64 predicted poses after the push, base frame.

    Returns:
        (..., N) float64 position errors [cm] and (..., N) float64 orientation errors [deg],
        the latter in [0, 180].
    """
    dxy_gt = after[..., :2, 3] - before[..., :2, 3]
    dxy_pred = predicted[..., :2, 3] - before[..., :2, 3]
    yaw_before = planar_yaw(before)
    # Unwrapped turns: yaws lie in (-pi, pi], so these lie in (-2 pi, 2 pi); only their
    # difference is wrapped, once (wrapping each turn as well would change nothing).
    dtheta_gt = planar_yaw(after) - yaw_before
    dtheta_pred = planar_yaw(predicted) - yaw_before
    position_cm = 100.0 * np.linalg.norm(dxy_pred - dxy_gt, axis=-1)
    orientation_deg = np.degrees(np.abs(wrap_angle(dtheta_pred - dtheta_gt)))
    return position_cm, orientation_deg


def symmetric_errors(objects: ObjectSet, reference: NDArray[np.float64],
                     predicted: NDArray[np.float64]) -> NDArray[np.float64]:
    """Symmetry-aware orientation errors [deg] of the scene's objects.

    Args:
        objects: the scene's shapes (sizes, e1, e2 of its N objects).
        reference: (..., N, 4, 4) float64 true poses, base frame.
        predicted: (..., N, 4, 4) float64 predicted poses, base frame.

    Returns:
        (..., N) float64 errors in [0, 180] deg.
    """
    errors = np.empty(np.broadcast_shapes(reference.shape, predicted.shape)[:-2])
    for i in range(objects.num_objects):
        symmetry = shape_symmetry(objects.sizes[i], float(objects.e1[i]), float(objects.e2[i]))
        errors[..., i] = symmetric_rotation_error(reference[..., i, :3, :3],
                                                  predicted[..., i, :3, :3], symmetry)
    return errors


@dataclass(frozen=True)
class ObjectErrors:
    """Per-object errors of one model on a list of tuples, M objects in all.

    Attributes:
        num_objects: (M,) int64, objects in the object's scene.
        shape_class: (M,) uint8, :class:`ShapeClass` of the object.
        moved: (M,) bool, the object moved (module docstring).
        position_cm: (M,) float64 position errors [cm].
        orientation_deg: (M,) float64 planar yaw errors [deg].
        symmetric_deg: (M,) float64 symmetry-aware orientation errors [deg].
    """

    num_objects: NDArray[np.int64]
    shape_class: NDArray[np.uint8]
    moved: NDArray[np.bool_]
    position_cm: NDArray[np.float64]
    orientation_deg: NDArray[np.float64]
    symmetric_deg: NDArray[np.float64]

    def summary(self, mask: NDArray[np.bool_] | None = None) -> dict[str, Any]:
        """``{"count", "position_cm", "orientation_deg", "rot_sym_deg"}`` (each ``{"mean",
        "std"}``; null for no object) of the objects selected by ``mask`` ((M,) bool; all
        when None)."""
        keep = np.ones(self.moved.shape, bool) if mask is None else mask

        def stats(values: NDArray[np.float64]) -> dict[str, float | None]:
            chosen = values[keep]
            if chosen.size == 0:
                return {"mean": None, "std": None}
            return {"mean": float(np.mean(chosen)), "std": float(np.std(chosen))}

        return {"count": int(np.count_nonzero(keep)), "position_cm": stats(self.position_cm),
                "orientation_deg": stats(self.orientation_deg),
                "rot_sym_deg": stats(self.symmetric_deg)}


def object_errors(model: DynamicsModel, tuples: Iterable[PushTuple], *,
                  progress: bool = False) -> ObjectErrors:
    """Every object's errors under ``model`` (one ``predict`` call per tuple, K = 1).

    Each tuple's table height reaches the model with its scene (:meth:`ObjectSet.before_push`).

    Raises:
        ValueError: no tuples.
    """
    columns: dict[str, list[NDArray[Any]]] = {name: [] for name in ObjectErrors.__annotations__}
    for t in tqdm(tuples, desc=f"evaluate {model.name}", disable=not progress, leave=False):
        scene = ObjectSet.before_push(t)
        push = PushBatch(t.push_start[None].astype(np.float64), np.array([float(t.push_yaw)]))
        predicted = model.predict(t.poses_before[None], scene, push)[0]
        position_cm, orientation_deg = push_errors(t.poses_before, t.poses_after, predicted)
        moved_by = 100.0 * np.linalg.norm(t.poses_after[:, :2, 3] - t.poses_before[:, :2, 3],
                                          axis=-1)
        turned_by = symmetric_errors(scene, t.poses_before, t.poses_after)
        columns["num_objects"].append(np.full(t.num_objects, t.num_objects, np.int64))
        columns["shape_class"].append(np.asarray(t.shape_class, np.uint8))
        columns["moved"].append((moved_by > 100.0 * MOVED_DISPLACEMENT_M)
                                | (turned_by > MOVED_ROTATION_DEG))
        columns["position_cm"].append(position_cm)
        columns["orientation_deg"].append(orientation_deg)
        columns["symmetric_deg"].append(symmetric_errors(scene, t.poses_after, predicted))
    if not columns["moved"]:
        raise ValueError("no tuples to evaluate")
    return ObjectErrors(**{name: np.concatenate(parts) for name, parts in columns.items()})


@dataclass(frozen=True, eq=False)
class RecognisedScene:
    """What perception made of one tuple's stored cloud.

    Attributes:
        objects: the recognised scene (every recognised object, spurious ones included), base
            frame, with the tuple's table height.
        matches: (K, 2) int64 (recognised index, true index) pairs; unmatched objects on either
            side carry no error.
    """

    objects: ObjectSet
    matches: NDArray[np.int64]


def recognised_object_errors(model: DynamicsModel, tuples: Sequence[PushTuple],
                             scenes: Sequence[RecognisedScene], *,
                             progress: bool = False) -> ObjectErrors:
    """Errors of ``model`` fed the *recognised* scene of each tuple (the robot's view).

    The model predicts the recognised objects' poses after the tuple's push. For a recognised
    object matched to a true one, its predicted motion ``T_pred_after T_rec_before^-1`` is
    applied to the true pose before the push, and that is scored like :func:`object_errors`
    scores a prediction: the perception's static pose error does not count, its effect on the
    predicted motion does. A recognised box's body axes may be a relabelling of the true ones;
    the motion is the same whatever the labels. Only matched objects are scored.

    Raises:
        ValueError: tuples and scenes differ in number, or no object was matched.
    """
    if len(tuples) != len(scenes):
        raise ValueError(f"{len(tuples)} tuples but {len(scenes)} recognised scenes")
    columns: dict[str, list[NDArray[Any]]] = {name: [] for name in ObjectErrors.__annotations__}
    for t, seen in tqdm(list(zip(tuples, scenes, strict=True)), desc=f"evaluate {model.name}",
                        disable=not progress, leave=False):
        if not len(seen.matches):
            continue
        push = PushBatch(t.push_start[None].astype(np.float64), np.array([float(t.push_yaw)]))
        predicted = model.predict(seen.objects.poses[None], seen.objects, push)[0]
        rec, true = seen.matches[:, 0], seen.matches[:, 1]
        motion = predicted[rec] @ np.linalg.inv(seen.objects.poses[rec])
        before, after = t.poses_before[true], t.poses_after[true]
        estimate = motion @ before
        truth = ObjectSet(before, t.sizes[true], t.e1[true], t.e2[true], float(t.table_z))
        position_cm, orientation_deg = push_errors(before, after, estimate)
        moved_by = 100.0 * np.linalg.norm(after[:, :2, 3] - before[:, :2, 3], axis=-1)
        columns["num_objects"].append(np.full(len(true), t.num_objects, np.int64))
        columns["shape_class"].append(np.asarray(t.shape_class, np.uint8)[true])
        columns["moved"].append((moved_by > 100.0 * MOVED_DISPLACEMENT_M)
                                | (symmetric_errors(truth, before, after) > MOVED_ROTATION_DEG))
        columns["position_cm"].append(position_cm)
        columns["orientation_deg"].append(orientation_deg)
        columns["symmetric_deg"].append(symmetric_errors(truth, after, estimate))
    if not columns["moved"]:
        raise ValueError("no recognised object matched a true one")
    return ObjectErrors(**{name: np.concatenate(parts) for name, parts in columns.items()})


def _breakdown(errors: ObjectErrors, mask: NDArray[np.bool_] | None = None) -> dict[str, Any]:
    """Summary of the selected objects, and of those of them that moved and did not."""
    keep = np.ones(errors.moved.shape, bool) if mask is None else mask
    return {**errors.summary(keep), "moved": errors.summary(keep & errors.moved),
            "unmoved": errors.summary(keep & ~errors.moved)}


def evaluate_model(
    model: DynamicsModel, tuples: Sequence[PushTuple], *, progress: bool = False,
    recognised: Sequence[RecognisedScene] | None = None,
) -> dict[str, Any]:
    """Dynamics errors of any backend on push tuples (see the module docstring).

    Args:
        model: the backend (one ``predict`` call per tuple, K = 1).
        tuples: the test tuples.
        progress: show a tqdm bar.
        recognised: the recognised scene of every tuple, to feed the model those instead of
            the true shapes (:func:`recognised_object_errors`).

    Returns:
        ``{"model", "num_tuples", "overall": summary, "moved": summary, "unmoved": summary,
        "by_num_objects": {"1": summary, ...}, "by_shape_class": {"box": summary + "moved" +
        "unmoved", "cylinder": ...}}`` where a summary is ``{"count", "position_cm": {"mean",
        "std"}, "orientation_deg": {...}, "rot_sym_deg": {...}}``.
    """
    errors = (object_errors(model, tuples, progress=progress) if recognised is None
              else recognised_object_errors(model, tuples, recognised, progress=progress))
    counts = sorted(int(n) for n in np.unique(errors.num_objects))
    return {
        "model": model.name,
        "num_tuples": len(tuples),
        "overall": errors.summary(),
        "moved": errors.summary(errors.moved),
        "unmoved": errors.summary(~errors.moved),
        "by_num_objects": {str(n): errors.summary(errors.num_objects == n) for n in counts},
        "by_shape_class": {c.name.lower(): _breakdown(errors, errors.shape_class == c)
                           for c in ShapeClass},
    }


def _flatten(summary: Mapping[str, Any]) -> dict[str, Any]:
    """A summary of :func:`evaluate_model` as the flat fields of :func:`evaluate_models`."""
    flat = {"count": summary["count"],
            "pos_err_cm": summary["position_cm"]["mean"],
            "pos_err_cm_std": summary["position_cm"]["std"],
            "rot_err_deg": summary["orientation_deg"]["mean"],
            "rot_err_deg_std": summary["orientation_deg"]["std"],
            "rot_sym_err_deg": summary["rot_sym_deg"]["mean"],
            "rot_sym_err_deg_std": summary["rot_sym_deg"]["std"]}
    for part in ("moved", "unmoved"):
        if part in summary:
            flat[part] = _flatten(summary[part])
    return flat


def evaluate_models(models: Mapping[str, DynamicsModel], tuples: Sequence[PushTuple],
                    progress: bool = False,
                    recognised: Sequence[RecognisedScene] | None = None) -> dict[str, Any]:
    """Every model on exactly the same tuples (and the same recognised scenes, if given).

    Returns:
        ``{"num_tuples": n, "models": {name: entry}}`` where an entry is ``{"count",
        "pos_err_cm", "pos_err_cm_std", "rot_err_deg", "rot_err_deg_std", "rot_sym_err_deg",
        "rot_sym_err_deg_std", "moved": {same}, "unmoved": {same}, "by_num_objects": {"1":
        {same}, ...}, "by_shape_class": {"box": {same, "moved", "unmoved"}, "cylinder": ...}}``
        (cm, deg; a mean or std over no object is null).
    """
    report: dict[str, Any] = {"num_tuples": len(tuples), "models": {}}
    for name, model in models.items():
        result = evaluate_model(model, tuples, progress=progress, recognised=recognised)
        entry = _flatten({**result["overall"], "moved": result["moved"],
                          "unmoved": result["unmoved"]})
        entry["by_num_objects"] = {n: _flatten(s) for n, s in result["by_num_objects"].items()}
        entry["by_shape_class"] = {c: _flatten(s) for c, s in result["by_shape_class"].items()}
        report["models"][name] = entry
    return report


def report_table(report: Mapping[str, Any]) -> str:
    """A report of :func:`evaluate_models` as a Markdown table: one row per model, columns
    position [cm] / yaw [deg] / symmetry-aware orientation [deg] overall, on moved and unmoved
    objects, and on moved boxes and moved cylinders."""
    groups = [("all", lambda e: e), ("moved", lambda e: e["moved"]),
              ("unmoved", lambda e: e["unmoved"]),
              ("moved boxes", lambda e: e["by_shape_class"]["box"]["moved"]),
              ("moved cylinders", lambda e: e["by_shape_class"]["cylinder"]["moved"])]

    def cell(entry: Mapping[str, Any]) -> str:
        values = (entry["pos_err_cm"], entry["rot_err_deg"], entry["rot_sym_err_deg"])
        if values[0] is None:
            return "-"
        return " / ".join(f"{v:.2f}" for v in values) + f" ({entry['count']})"

    header = "| model | " + " | ".join(name for name, _ in groups) + " |"
    lines = [f"{report['num_tuples']} tuples; each cell: position cm / yaw deg / "
             "symmetry-aware deg (objects)", "", header,
             "|---" * (len(groups) + 1) + "|"]
    for name, entry in report["models"].items():
        lines.append(f"| {name} | " + " | ".join(cell(pick(entry)) for _, pick in groups) + " |")
    return "\n".join(lines)
