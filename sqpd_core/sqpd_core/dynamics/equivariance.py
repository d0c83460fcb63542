"""SE(2) equivariance of the push dynamics models: a numerical check and the paper's study.

Both compare a model on a scene with the model on the same scene moved by a planar transform
``C = [[Rot(z, theta), (t_x, t_y, 0)], [0, 1]]`` of the robot base frame: object poses
``T <- C T``, push start ``p <- C p``, push yaw ``yaw <- yaw + theta``.

* :func:`numerical_equivariance`: ``f(C scene, C push)`` against ``C f(scene, push)`` for any
  :class:`~sqpd_core.dynamics.interface.DynamicsModel` (or a bare network, run with identity
  normalisation) on real push tuples. SQPD-Net (object-frame features) agrees to float32
  rounding; the world-frame MLP baseline does not.
* :func:`equivariance_study` (appendix D.2 "Details for equivariance study"): each model is
  trained on ONE single-object push tuple, then evaluated on that tuple (train error) and on
  ``copies`` random SE(2)-transformed copies of it (test error, poses before/after and push
  transformed alike); ``repeats`` such experiments on different objects/poses (10 x 9 = 90
  evaluations in the paper). SQPD-Net's test error equals its train error (ratio ~ 1) as long as
  the train error is well above float32 rounding (~1e-6 cm); the MLP's test error is orders of
  magnitude larger than its train error.

Normalisation: :meth:`Normalization.fit` rejects fewer than 2 ego samples (the standard deviation
of one sample is undefined), so the study trains with :meth:`Normalization.identity` (inputs and
the position output in SI units, as in the untrained-network tests). Training uses the loss of
:func:`~sqpd_core.dynamics.loss.push_loss`, plain Adam, no noise augmentation.

Errors are those of :func:`~sqpd_core.dynamics.evaluation.push_errors`: position error
``|dxy_pred - dxy_gt|`` of the object origin in the base frame [cm], orientation error
``|wrap(dtheta_pred - dtheta_gt)|`` of the planar yaw (yaw of ``C`` in ``T = C U``) [deg].
The figure is :func:`~sqpd_core.dynamics.plots.plot_equivariance_study`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from sqpd_core.data.dataset import PushTuple
from sqpd_core.dynamics.dataset import PushSampleDataset
from sqpd_core.dynamics.evaluation import planar_yaw, push_errors
from sqpd_core.dynamics.interface import DynamicsModel, ObjectSet, PushBatch
from sqpd_core.dynamics.loss import push_loss
from sqpd_core.dynamics.sqpdnet import (
    LearnedDynamics,
    Normalization,
    PushDynamicsNet,
    build_net,
    predict_deltas,
)
from sqpd_core.geometry import se2_pose, wrap_angle

__all__ = [
    "DEFAULT_LR",
    "DEFAULT_STEPS",
    "MAX_TRANSLATION",
    "MIN_DISPLACEMENT",
    "equivariance_study",
    "fit_single_tuple",
    "numerical_equivariance",
    "random_planar_transforms",
    "transform_tuple",
]

MAX_TRANSLATION = 0.5  # m, half-width of the uniform xy translation of the random transforms
MIN_DISPLACEMENT = 0.01  # m, planar displacement a study tuple's object must have
DEFAULT_STEPS = 150  # Adam steps per single-tuple fit: train error ~0.01 mm (> float32 rounding)
DEFAULT_LR = 5e-4  # Adam learning rate of the single-tuple fits (the training default)
ORIENTATION_WEIGHT = 0.1  # w of the loss, as in TrainConfig


def random_planar_transforms(
    count: int, rng: np.random.Generator, max_translation: float = MAX_TRANSLATION
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Random planar transforms of the base frame.

    Args:
        count: number of transforms.
        rng: the only source of randomness.
        max_translation: t_x, t_y ~ U(-max_translation, max_translation) (m).

    Returns:
        C: (count, 4, 4) float64 ``[[Rot(z, theta), (t_x, t_y, 0)], [0, 1]]``, base frame.
        theta: (count,) float64 rotation angles (rad), ~ U(-pi, pi).
    """
    theta = rng.uniform(-np.pi, np.pi, count)
    t = rng.uniform(-max_translation, max_translation, (count, 2))
    return se2_pose(t[:, 0], t[:, 1], theta), theta


def transform_tuple(item: PushTuple, C: NDArray[np.float64], theta: float) -> PushTuple:
    """``item`` with the whole scene and push moved by the planar transform ``C``.

    Args:
        item: a push tuple (base frame).
        C: (4, 4) float64 planar transform (see :func:`random_planar_transforms`).
        theta: its rotation angle (rad); the push yaw becomes ``wrap(yaw + theta)``.

    Returns:
        The transformed tuple: poses before/after ``C @ T``, push start ``C p``; shapes, push
        distance, table height and provenance unchanged; no point cloud (it is not moved).
    """
    return replace(
        item,
        poses_before=C @ item.poses_before,
        poses_after=C @ item.poses_after,
        push_start=C[:3, :3] @ item.push_start + C[:3, 3],
        push_yaw=np.asarray(wrap_angle(float(item.push_yaw) + theta), dtype=np.float64),
        cloud=np.zeros((0, 3), np.float32),
        cloud_labels=np.zeros(0, np.uint8),
    )


def _as_model(model: DynamicsModel | PushDynamicsNet) -> DynamicsModel:
    """A bare network behind the DynamicsModel protocol (identity normalisation)."""
    if isinstance(model, PushDynamicsNet):
        return LearnedDynamics(model, Normalization.identity())
    return model


def _rotation_angle(Ra: NDArray[np.float64], Rb: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 3, 3) rotations -> (...) angle (rad) of ``Ra^T Rb``; accurate for small angles."""
    chord = np.linalg.norm(Ra - Rb, axis=(-2, -1)) / np.sqrt(8.0)
    return 2.0 * np.arcsin(np.clip(chord, 0.0, 1.0))


def numerical_equivariance(
    model: DynamicsModel | PushDynamicsNet,
    tuples: Sequence[PushTuple],
    num_transforms: int = 1000,
    *,
    rng: np.random.Generator | None = None,
    max_translation: float = MAX_TRANSLATION,
) -> dict[str, Any]:
    """Largest deviation of ``f(C scene, C push)`` from ``C f(scene, push)`` over random ``C``.

    For every tuple, ``num_transforms`` random planar transforms (``theta ~ U(-pi, pi)``,
    ``t_xy ~ U(-max_translation, max_translation)``) are applied to ``poses_before`` and the push
    and predicted in one ``predict`` call (K = num_transforms + 1) with the tuple's shapes; the
    tuple's ``poses_after`` are not used.

    Args:
        model: any backend, or a bare :class:`PushDynamicsNet` (switched to eval mode and run
            in float32 with :meth:`Normalization.identity`); each tuple's table height
            reaches it with the scene (:meth:`ObjectSet.before_push`).
        tuples: real push tuples (any object counts).
        num_transforms: transforms per tuple.
        rng: source of the transforms (default ``np.random.default_rng(0)``).
        max_translation: half-width of the translation range (m).

    Returns:
        ``{"model", "num_tuples", "num_transforms" (per tuple), "num_predictions" (object
        poses compared), "max_position_dev_m" (Euclidean, 3-D origin), "max_yaw_dev_rad"
        (wrapped planar yaw), "max_rotation_dev_rad" (full 3-D rotation angle),
        "mean_position_dev_m", "max_base_motion_m" (largest predicted displacement of the
        untransformed scenes, to show the model is no no-op)}``.
    """
    if not tuples:
        raise ValueError("numerical_equivariance: no tuples")
    if num_transforms < 1:
        raise ValueError(f"num_transforms: expected >= 1, got {num_transforms}")
    rng = np.random.default_rng(0) if rng is None else rng
    position: list[NDArray[np.float64]] = []
    yaw: list[NDArray[np.float64]] = []
    rotation: list[NDArray[np.float64]] = []
    base_motion = 0.0
    name = ""
    for item in tuples:
        backend = _as_model(model)
        name = backend.name
        C, theta = random_planar_transforms(num_transforms, rng, max_translation)
        before = item.poses_before
        poses = np.concatenate([before[None], C[:, None] @ before[None]])  # (1 + T, N, 4, 4)
        moved_start = np.einsum("tij,j->ti", C[:, :3, :3], item.push_start) + C[:, :3, 3]
        starts = np.concatenate([item.push_start[None], moved_start])  # (1 + T, 3)
        push = PushBatch(starts.astype(np.float64), float(item.push_yaw) + np.r_[0.0, theta])
        predicted = backend.predict(poses, ObjectSet.before_push(item), push)
        base, moved = predicted[0], predicted[1:]
        expected = C[:, None] @ base[None]  # (T, N, 4, 4)
        position.append(np.linalg.norm(moved[..., :3, 3] - expected[..., :3, 3], axis=-1))
        yaw.append(np.abs(wrap_angle(planar_yaw(moved) - planar_yaw(expected))))
        rotation.append(_rotation_angle(moved[..., :3, :3], expected[..., :3, :3]))
        base_motion = max(base_motion, float(np.linalg.norm(
            base[:, :3, 3] - before[:, :3, 3], axis=-1).max()))
    position_all = np.concatenate([p.ravel() for p in position])
    return {
        "model": name,
        "num_tuples": len(tuples),
        "num_transforms": int(num_transforms),
        "num_predictions": int(position_all.size),
        "max_position_dev_m": float(position_all.max()),
        "mean_position_dev_m": float(position_all.mean()),
        "max_yaw_dev_rad": float(max(y.max() for y in yaw)),
        "max_rotation_dev_rad": float(max(r.max() for r in rotation)),
        "max_base_motion_m": base_motion,
    }


def fit_single_tuple(
    kind: str,
    item: PushTuple,
    *,
    steps: int = DEFAULT_STEPS,
    lr: float = DEFAULT_LR,
    seed: int = 0,
) -> tuple[LearnedDynamics, dict[str, float]]:
    """Train a fresh network of ``kind`` on one push tuple only (full batch, every step).

    No noise augmentation; identity normalisation (see the module docstring); the loss of
    :func:`push_loss` (cosine orientation term, weight 0.1); Adam with a constant ``lr``.

    Args:
        kind: 'sqpdnet' or 'mlp'.
        item: the training tuple (its ground-truth shape classes are used).
        steps: Adam steps.
        lr: learning rate.
        seed: torch seed of the initialisation (the caller's global torch RNG is untouched).

    Returns:
        The trained model (CPU, float32, ``table_z`` of ``item``) and the losses of the last
        step: ``{"loss", "position_m2", "orientation"}``.
    """
    if steps < 1:
        raise ValueError(f"steps: expected >= 1, got {steps}")
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = build_net(kind)
    normalization = Normalization.identity()
    egos, target, _ = PushSampleDataset.from_tuples([item], net.frame).all_samples()
    optimizer = torch.optim.Adam(net.parameters(), lr=lr)
    net.train()
    for _ in range(steps):
        losses = push_loss(*predict_deltas(net, normalization, egos), target,
                           orientation_weight=ORIENTATION_WEIGHT)
        optimizer.zero_grad(set_to_none=True)
        losses[0].backward()
        optimizer.step()
    final = dict(zip(("loss", "position_m2", "orientation"),
                     (float(x.detach()) for x in losses), strict=True))
    return LearnedDynamics(net, normalization), final


def _push_errors(
    model: DynamicsModel, tuples: Sequence[PushTuple]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Errors of ``model`` on K tuples of the same objects, in one ``predict`` call.

    Returns:
        (K, N) float64 position errors (cm) and (K, N) float64 orientation errors (deg).
    """
    first = tuples[0]
    before = np.stack([t.poses_before for t in tuples])
    after = np.stack([t.poses_after for t in tuples])
    push = PushBatch(np.stack([t.push_start for t in tuples]).astype(np.float64),
                     np.array([float(t.push_yaw) for t in tuples]))
    predicted = model.predict(before, ObjectSet.before_push(first), push)
    return push_errors(before, after, predicted)


def _study_tuples(
    pool: Sequence[PushTuple], repeats: int, rng: np.random.Generator, min_displacement: float
) -> list[PushTuple]:
    """``repeats`` distinct single-object tuples whose object moved, spread over objects.

    Objects are visited in a random order, round-robin, each contributing a random unused tuple,
    so different objects are used before any object is used twice.
    """
    by_object: dict[str, list[PushTuple]] = {}
    for t in pool:
        if t.num_objects != 1:
            continue
        moved = np.linalg.norm(t.poses_after[0, :2, 3] - t.poses_before[0, :2, 3])
        if moved >= min_displacement:
            by_object.setdefault(str(t.names[0]), []).append(t)
    available = sum(len(v) for v in by_object.values())
    if available < repeats:
        raise ValueError(f"equivariance study: {repeats} repeats need as many single-object "
                         f"tuples moved >= {min_displacement} m, the pool has {available}")
    queues = [[group[i] for i in rng.permutation(len(group))]
              for group in (by_object[name] for name in rng.permutation(sorted(by_object)))]
    chosen: list[PushTuple] = []
    while len(chosen) < repeats:
        for queue in queues:
            if queue and len(chosen) < repeats:
                chosen.append(queue.pop())
    return chosen


def _stats(values: NDArray[np.float64]) -> dict[str, float]:
    return {"mean": float(np.mean(values)), "std": float(np.std(values))}


def equivariance_study(
    tuples_pool: Sequence[PushTuple],
    models: Sequence[str] = ("sqpdnet", "mlp"),
    repeats: int = 10,
    copies: int = 9,
    *,
    steps: int = DEFAULT_STEPS,
    lr: float = DEFAULT_LR,
    seed: int = 0,
    rng: np.random.Generator | None = None,
    max_translation: float = MAX_TRANSLATION,
    min_displacement: float = MIN_DISPLACEMENT,
) -> dict[str, Any]:
    """The equivariance study of appendix D.2 (see the module docstring).

    Per repeat ``r``: one single-object tuple of the pool whose object moved >=
    ``min_displacement`` (a different tuple each repeat, different objects first), ``copies``
    random planar transforms of it, and for every model kind a fresh network initialised with
    torch seed ``seed + r`` (the same initial weights for every kind: the networks have the same
    layers) trained on that tuple only (:func:`fit_single_tuple`).

    Args:
        tuples_pool: candidate tuples (e.g. a validation split); others are skipped.
        models: model kinds to compare.
        repeats: experiments (training tuples).
        copies: transformed test copies per experiment.
        steps, lr: Adam steps and learning rate of every fit.
        seed: base torch seed of the initialisations.
        rng: picks the tuples and the transforms (default ``np.random.default_rng(0)``).
        max_translation: half-width of the translation range of the transforms (m).
        min_displacement: planar displacement a training tuple's object must have (m).

    Returns:
        ``{kind: summary}``; a summary has ``"num_evaluations"`` (repeats x copies),
        ``"train_position_cm"``, ``"test_position_cm"``, ``"train_orientation_deg"``,
        ``"test_orientation_deg"`` (each ``{"mean", "std"}`` over the evaluations, the train
        error of a repeat counted once per copy), ``"test_train_ratio"`` (mean test / mean
        train position error), ``"test_minus_train_position_cm"`` (``{"mean", "std"}`` of the
        per-evaluation difference), ``"config"`` and ``"per_repeat"`` (tuple, object, seed, final
        loss, train/test errors and ratio of each repeat).
    """
    if repeats < 1 or copies < 1:
        raise ValueError(f"repeats, copies: expected >= 1, got {repeats}, {copies}")
    rng = np.random.default_rng(0) if rng is None else rng
    chosen = _study_tuples(tuples_pool, repeats, rng, min_displacement)
    test_sets = []
    for item in chosen:
        C, theta = random_planar_transforms(copies, rng, max_translation)
        test_sets.append([transform_tuple(item, C[i], float(theta[i])) for i in range(copies)])

    config = {"repeats": repeats, "copies": copies, "steps": steps, "lr": lr, "seed": seed,
              "max_translation_m": max_translation, "min_displacement_m": min_displacement,
              "normalization": "identity", "noise_std": 0.0,
              "orientation_weight": ORIENTATION_WEIGHT}
    report: dict[str, Any] = {}
    for kind in models:
        rows: list[dict[str, Any]] = []
        train_pos, test_pos, train_rot, test_rot = [], [], [], []
        for r, (item, test_set) in enumerate(zip(chosen, test_sets, strict=True)):
            model, final = fit_single_tuple(kind, item, steps=steps, lr=lr, seed=seed + r)
            position, orientation = _push_errors(model, [item, *test_set])  # (1 + copies, 1)
            train_pos.append(np.full(copies, position[0, 0]))
            train_rot.append(np.full(copies, orientation[0, 0]))
            test_pos.append(position[1:, 0])
            test_rot.append(orientation[1:, 0])
            rows.append({
                "tuple": f"{int(item.sequence)}/{int(item.step)}",
                "object": str(item.names[0]),
                "gt_displacement_cm": float(100.0 * np.linalg.norm(
                    item.poses_after[0, :2, 3] - item.poses_before[0, :2, 3])),
                "seed": seed + r,
                "final_loss": final["loss"],
                "train_position_cm": float(position[0, 0]),
                "test_position_cm": _stats(position[1:, 0]),
                "test_train_ratio": float(position[1:, 0].mean() / position[0, 0]),
                "train_orientation_deg": float(orientation[0, 0]),
                "test_orientation_deg": _stats(orientation[1:, 0]),
            })
        train_p, test_p = np.concatenate(train_pos), np.concatenate(test_pos)
        report[kind] = {
            "num_evaluations": int(test_p.size),
            "train_position_cm": _stats(train_p),
            "test_position_cm": _stats(test_p),
            "test_train_ratio": float(test_p.mean() / train_p.mean()),
            "test_minus_train_position_cm": _stats(test_p - train_p),
            "train_orientation_deg": _stats(np.concatenate(train_rot)),
            "test_orientation_deg": _stats(np.concatenate(test_rot)),
            "config": config,
            "per_repeat": rows,
        }
    return report

