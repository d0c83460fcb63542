"""Dynamics errors of any backend on push tuples, and every backend on the same tuples.

Metrics (docs/ARCHITECTURE.md, "Metrics"): per object, moved or not,

* position error ``|dxy_pred - dxy_gt|`` [cm] of the object origin in the robot base frame, with
  ``dxy = xy_after - xy_before``;
* orientation error ``|wrap(dtheta_pred - dtheta_gt)|`` [deg] of the planar yaw (the yaw of
  ``C`` in ``T = C U``), with ``dtheta = yaw_after - yaw_before``;

mean and std, overall and by object count. ``wrap`` maps an angle to (-pi, pi] modulo 2 pi, so
for an object at yaw 179 deg that turns +2 deg to -179 deg, a prediction of -179 deg (a turn of
+2 deg, or of -358 deg) has error 0 and the no-motion prediction has error 2 deg.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm.auto import tqdm

from sqpd_core.data.dataset import PushTuple
from sqpd_core.dynamics.interface import DynamicsModel, ObjectSet, PushBatch
from sqpd_core.geometry import planar_frame, wrap_angle, yaw_of

__all__ = ["evaluate_model", "evaluate_models", "planar_yaw", "push_errors"]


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


def _summary(position_cm: NDArray[np.float64], orientation_deg: NDArray[np.float64]
             ) -> dict[str, Any]:
    """Count, mean and std of per-object errors ((M,) float64 each, cm and deg)."""
    return {
        "count": int(position_cm.size),
        "position_cm": {"mean": float(np.mean(position_cm)), "std": float(np.std(position_cm))},
        "orientation_deg": {"mean": float(np.mean(orientation_deg)),
                            "std": float(np.std(orientation_deg))},
    }


def evaluate_model(
    model: DynamicsModel, tuples: Iterable[PushTuple], *, progress: bool = False
) -> dict[str, Any]:
    """Dynamics errors of any backend on push tuples (see the module docstring).

    Every object counts, moved or not. Each tuple's table height reaches the model with its
    scene (:meth:`ObjectSet.before_push`).

    Args:
        model: the backend (one ``predict`` call per tuple, K = 1).
        tuples: the test tuples.
        progress: show a tqdm bar.

    Returns:
        ``{"model", "num_tuples", "overall": summary, "by_num_objects": {"1": summary, ...}}``
        where a summary is ``{"count", "position_cm": {"mean", "std"}, "orientation_deg":
        {...}}`` over every object of the tuples concerned.
    """
    position: dict[int, list[NDArray[np.float64]]] = {}
    orientation: dict[int, list[NDArray[np.float64]]] = {}
    for t in tqdm(tuples, desc=f"evaluate {model.name}", disable=not progress, leave=False):
        push = PushBatch(t.push_start[None].astype(np.float64), np.array([float(t.push_yaw)]))
        predicted = model.predict(t.poses_before[None], ObjectSet.before_push(t), push)[0]
        position_cm, orientation_deg = push_errors(t.poses_before, t.poses_after, predicted)
        position.setdefault(t.num_objects, []).append(position_cm)
        orientation.setdefault(t.num_objects, []).append(orientation_deg)
    if not position:
        raise ValueError("no tuples to evaluate")
    counts = sorted(position)
    return {
        "model": model.name,
        "num_tuples": sum(len(position[n]) for n in counts),
        "overall": _summary(np.concatenate([np.concatenate(position[n]) for n in counts]),
                            np.concatenate([np.concatenate(orientation[n]) for n in counts])),
        "by_num_objects": {str(n): _summary(np.concatenate(position[n]),
                                            np.concatenate(orientation[n])) for n in counts},
    }


def _flatten(summary: Mapping[str, Any]) -> dict[str, Any]:
    """A summary of :func:`evaluate_model` as the flat fields of :func:`evaluate_models`."""
    return {"count": summary["count"],
            "pos_err_cm": summary["position_cm"]["mean"],
            "pos_err_cm_std": summary["position_cm"]["std"],
            "rot_err_deg": summary["orientation_deg"]["mean"],
            "rot_err_deg_std": summary["orientation_deg"]["std"]}


def evaluate_models(models: Mapping[str, DynamicsModel], tuples: Sequence[PushTuple],
                    progress: bool = False) -> dict[str, Any]:
    """Every model on exactly the same tuples.

    Returns:
        ``{"num_tuples": n, "models": {name: {"count", "pos_err_cm", "pos_err_cm_std",
        "rot_err_deg", "rot_err_deg_std", "by_num_objects": {"1": {...}, ...}}}}`` (cm, deg).
    """
    report: dict[str, Any] = {"num_tuples": len(tuples), "models": {}}
    for name, model in models.items():
        result = evaluate_model(model, tuples, progress=progress)
        entry = _flatten(result["overall"])
        entry["by_num_objects"] = {n: _flatten(s) for n, s in result["by_num_objects"].items()}
        report["models"][name] = entry
    return report
