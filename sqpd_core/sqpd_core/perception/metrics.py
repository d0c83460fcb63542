"""Perception metrics: segmentation mIoU with Hungarian matching, object count, Chamfer distance,
and the position / size errors of matched superquadric fits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree


@dataclass(frozen=True, eq=False)
class SegmentationScore:
    """Agreement of a predicted instance labelling with the true one, on the same points.

    Attributes:
        miou: sum of the matched pairs' IoU divided by max(number of true, number of predicted
            objects) [-], so a missed or a spurious object counts as IoU 0; 1.0 when both have no
            object.
        count_correct: whether the predicted number of objects equals the true number.
        matches: (K, 2) int64, matched (true label, predicted label) pairs (labels >= 1).
        iou: (K,) float64 [-], IoU of each matched pair.
    """

    miou: float
    count_correct: bool
    matches: np.ndarray
    iou: np.ndarray


def segmentation_score(true_labels: np.ndarray, predicted_labels: np.ndarray
                       ) -> SegmentationScore:
    """Match predicted to true objects by maximum total IoU (Hungarian) and score the labelling.

    Label 0 is "no object" in both (table, noise); every other value is one object. The objects
    counted are the labels present in each array.

    Args:
        true_labels: (M,) int, ground-truth label per point.
        predicted_labels: (M,) int, predicted label per point.

    Returns:
        The :class:`SegmentationScore`.

    Raises:
        ValueError: if the two arrays are not 1-D of the same length.
    """
    true_labels = np.asarray(true_labels).astype(np.int64)
    predicted_labels = np.asarray(predicted_labels).astype(np.int64)
    if true_labels.ndim != 1 or true_labels.shape != predicted_labels.shape:
        raise ValueError(f"labels: expected two (M,) arrays, got {true_labels.shape} and "
                         f"{predicted_labels.shape}")
    true_ids = np.unique(true_labels[true_labels > 0])
    pred_ids = np.unique(predicted_labels[predicted_labels > 0])
    count_correct = len(true_ids) == len(pred_ids)
    if not len(true_ids) or not len(pred_ids):
        empty = np.zeros((0, 2), dtype=np.int64)
        return SegmentationScore(miou=float(not len(true_ids) and not len(pred_ids)),
                                 count_correct=count_correct, matches=empty,
                                 iou=np.zeros(0))
    true_masks = true_labels[None, :] == true_ids[:, None]
    pred_masks = predicted_labels[None, :] == pred_ids[:, None]
    intersection = true_masks.astype(np.int64) @ pred_masks.T.astype(np.int64)
    union = true_masks.sum(axis=1)[:, None] + pred_masks.sum(axis=1)[None, :] - intersection
    iou = intersection / union
    rows, cols = linear_sum_assignment(iou, maximize=True)
    matched = iou[rows, cols]
    return SegmentationScore(
        miou=float(matched.sum() / max(len(true_ids), len(pred_ids))),
        count_correct=count_correct,
        matches=np.column_stack([true_ids[rows], pred_ids[cols]]),
        iou=matched.astype(np.float64),
    )


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance: the mean of the two mean nearest-neighbour distances [m].

    ``0.5 (mean_a min_b |a - b| + mean_b min_a |a - b|)``.

    Args:
        a: (N, 3) float, points [m]; b: (K, 3) float, points [m], same frame; N, K >= 1.

    Raises:
        ValueError: if a set is empty or not (., 3).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != 3 or b.shape[1] != 3 or not len(a) \
            or not len(b):
        raise ValueError(f"chamfer_distance needs two non-empty (., 3) sets, got {a.shape} and "
                         f"{b.shape}")
    a_to_b = cKDTree(b).query(a)[0]
    b_to_a = cKDTree(a).query(b)[0]
    return float(0.5 * (a_to_b.mean() + b_to_a.mean()))


def position_error(pose_fit: np.ndarray, pose_true: np.ndarray) -> float:
    """Distance between the two superquadric origins [m].

    Args:
        pose_fit, pose_true: (4, 4) float, body frames in the base frame.
    """
    return float(np.linalg.norm(np.asarray(pose_fit)[:3, 3] - np.asarray(pose_true)[:3, 3]))


def size_error(pose_fit: np.ndarray, sizes_fit: np.ndarray, pose_true: np.ndarray,
               sizes_true: np.ndarray) -> np.ndarray:
    """Per-axis |half-size difference| after pairing each fitted body axis with a true one.

    The same box can be described with its body axes permuted (a box lying on another face, or
    the shape alignment of appendix C.2), so the fitted axes are paired with the true axes they
    are most parallel to (Hungarian on |R_fit^T R_true|) before the sizes are compared.

    Args:
        pose_fit, pose_true: (4, 4) float, body frames in the base frame.
        sizes_fit, sizes_true: (3,) float, half-extents a1 a2 a3 [m] along those body axes.

    Returns:
        (3,) float64 [m], |a_fit_i - a_true_pi(i)| for the fitted axes i = 1..3.
    """
    alignment = np.abs(np.asarray(pose_fit)[:3, :3].T @ np.asarray(pose_true)[:3, :3])
    rows, cols = linear_sum_assignment(alignment, maximize=True)
    return np.abs(np.asarray(sizes_fit, dtype=np.float64)[rows]
                  - np.asarray(sizes_true, dtype=np.float64)[cols])
