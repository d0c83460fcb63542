"""Joining and splitting segments by fit error (perception.splitting), the perception scoring
(perception.evaluation) and the dynamics evaluation on recognised shapes, on synthetic scenes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sqpd_core.data.dataset import iter_split
from sqpd_core.data.objects import BOX_EXPONENTS, ShapeClass
from sqpd_core.dynamics.evaluation import (
    RecognisedScene,
    object_errors,
    recognised_object_errors,
)
from sqpd_core.dynamics.interface import ObjectSet
from sqpd_core.dynamics.static import StaticModel
from sqpd_core.geometry import make_pose
from sqpd_core.perception.evaluation import (
    ScoreConfig,
    TrueObject,
    aligned_rotation,
    sample_object_surface,
    score_scene,
)
from sqpd_core.perception.fitting import FitConfig, FittedSuperquadric
from sqpd_core.perception.metrics import segmentation_score
from sqpd_core.perception.segmentation import SegmentationConfig, segment_cloud
from sqpd_core.perception.splitting import SplitConfig, join_pieces, split_merged

DATA = Path(__file__).resolve().parents[1] / "data" / "push_small"
TABLE_Z = 0.243
VIEWPOINT = np.array([0.06, 0.0, 0.96])


def _box(x: float, y: float, yaw: float, half: tuple[float, float, float]) -> TrueObject:
    c, s = math.cos(yaw), math.sin(yaw)
    pose = make_pose(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]),
                     [x, y, TABLE_Z + half[2]])
    return TrueObject(ShapeClass.BOX, pose, np.array(half), *BOX_EXPONENTS)


def _visible_points(objects: list[TrueObject], count: int, seed: int) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    """(M, 3) points of the objects' top and camera-facing sides (no bottom), 0.5 mm noise,
    and their (M,) labels 1..K."""
    rng = np.random.default_rng(seed)
    points, labels = [], []
    for k, obj in enumerate(objects, start=1):
        p = sample_object_surface(obj, count, rng)
        body = (p - obj.pose[:3, 3]) @ obj.pose[:3, :3]
        on_face = np.abs(np.abs(body) - obj.half_extents) < 1e-9
        normal = (np.sign(body) * on_face) @ obj.pose[:3, :3].T
        keep = (np.einsum("ij,ij->i", normal, VIEWPOINT - p) > 0) & (p[:, 2] > TABLE_Z + 1e-3)
        points.append(p[keep])
        labels.append(np.full(int(keep.sum()), k, dtype=np.uint32))
    cloud = np.concatenate(points) + rng.normal(0.0, 0.0005, size=(sum(map(len, points)), 3))
    return cloud, np.concatenate(labels)


def test_touching_boxes_of_one_height_are_split() -> None:
    """Two 4 cm high boxes side by side, touching: no concave crease, one segment; the split by
    fit error parts them."""
    # B, turned by 0.5 rad, reaches down to y = -0.01 (half its y extent: 0.0296 m): A's edge.
    objects = [_box(0.40, -0.03, 0.0, (0.03, 0.02, 0.02)),
               _box(0.40, 0.0196, 0.5, (0.025, 0.02, 0.02))]
    cloud, truth = _visible_points(objects, 6000, seed=0)
    merged = segment_cloud(cloud, VIEWPOINT, SegmentationConfig())
    assert len(np.unique(merged[merged > 0])) == 1
    split = split_merged(cloud, merged, TABLE_Z, FitConfig(), SplitConfig(),
                         np.random.default_rng(0))
    score = segmentation_score(truth, split)
    assert score.count_correct and score.miou > 0.95


def test_one_box_is_not_split_and_two_pieces_are_joined() -> None:
    box = _box(0.42, 0.0, 0.5, (0.05, 0.03, 0.03))
    cloud, truth = _visible_points([box], 6000, seed=1)
    rng = np.random.default_rng(0)
    whole = split_merged(cloud, truth, TABLE_Z, FitConfig(), SplitConfig(), rng)
    assert len(np.unique(whole)) == 1
    # An occluder's shadow cuts the box in two pieces 1 cm apart.
    along = (cloud - box.pose[:3, 3]) @ box.pose[:3, 0]
    keep = np.abs(along) > 0.005
    pieces = np.where(along[keep] > 0, 2, 1).astype(np.uint32)
    joined = join_pieces(cloud[keep], pieces, TABLE_Z, FitConfig(), SplitConfig(), rng)
    assert len(np.unique(joined)) == 1 and joined.min() == 1


def test_pieces_join_when_their_union_fits_as_well_as_they_do() -> None:
    """A large object's fit error grows past max_fit_error (here set below the 0.5 mm point
    noise, so every fit exceeds it): its pieces still join when the union fits as well as the
    pieces do (within 1 / gain, the split rule's ratio), two distinct boxes 1 cm apart do not."""
    config = SplitConfig(max_fit_error=0.0003)
    box = _box(0.42, 0.0, 0.3, (0.09, 0.06, 0.012))
    cloud, _ = _visible_points([box], 8000, seed=3)
    along = (cloud - box.pose[:3, 3]) @ box.pose[:3, 0]
    keep = np.abs(along) > 0.005
    pieces = np.where(along[keep] > 0, 2, 1).astype(np.uint32)
    joined = join_pieces(cloud[keep], pieces, TABLE_Z, FitConfig(), config,
                         np.random.default_rng(0))
    assert len(np.unique(joined)) == 1
    two = [_box(0.40, -0.035, 0.0, (0.03, 0.02, 0.02)), _box(0.40, 0.025, 0.5, (0.025, 0.02, 0.03))]
    cloud, truth = _visible_points(two, 6000, seed=4)
    kept = join_pieces(cloud, truth, TABLE_Z, FitConfig(), config, np.random.default_rng(0))
    assert segmentation_score(truth, kept).count_correct


def test_small_segments_join_their_neighbour_or_vanish() -> None:
    cloud, truth = _visible_points([_box(0.40, 0.0, 0.0, (0.03, 0.03, 0.03))], 4000, seed=2)
    labels = truth.copy()
    labels[:5] = 2  # a 5-point fragment of the box
    far = np.array([[0.55, 0.15, 0.30]] * 3)  # 3 stray points far away
    joined = join_pieces(np.vstack([cloud, far]), np.concatenate([labels, [3, 3, 3]]),
                         TABLE_Z, FitConfig(), SplitConfig(), np.random.default_rng(0))
    assert np.all(joined[: len(cloud)] == 1) and np.all(joined[len(cloud):] == 0)


def test_sampled_true_surface_lies_on_the_object() -> None:
    rng = np.random.default_rng(0)
    box = _box(0.4, 0.1, 1.0, (0.05, 0.02, 0.03))
    body = (sample_object_surface(box, 500, rng) - box.pose[:3, 3]) @ box.pose[:3, :3]
    np.testing.assert_allclose(np.max(np.abs(body) / box.half_extents, axis=1), 1.0)
    cylinder = TrueObject(ShapeClass.CYLINDER, box.pose, np.array([0.03, 0.03, 0.05]), 0.2, 1.0)
    body = (sample_object_surface(cylinder, 500, rng) - box.pose[:3, 3]) @ box.pose[:3, :3]
    radius = np.linalg.norm(body[:, :2], axis=1)
    on_side = np.isclose(radius, 0.03)
    assert np.all(on_side | np.isclose(np.abs(body[:, 2]), 0.05))
    assert 0.4 < on_side.mean() < 0.9  # side 2 pi r h = 0.0188, caps 2 pi r^2 = 0.0057 m^2


def test_a_perfect_fit_scores_zero_even_with_relabelled_axes() -> None:
    box = _box(0.4, 0.0, 0.4, (0.05, 0.03, 0.02))
    # the same box described with body x and y swapped (and x flipped to stay a rotation)
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    fit = FittedSuperquadric(make_pose(box.pose[:3, :3] @ turn, box.pose[:3, 3]),
                             np.array([0.03, 0.05, 0.02]), *BOX_EXPONENTS, ShapeClass.BOX, 0.0)
    np.testing.assert_allclose(aligned_rotation(fit.pose[:3, :3], box.pose[:3, :3]),
                               box.pose[:3, :3], atol=1e-12)
    cloud, labels = _visible_points([box], 2000, seed=3)
    score = score_scene(labels, labels, [fit], [box], ScoreConfig(), np.random.default_rng(0))
    assert score.num_matched == 1 and score.miou == 1.0
    position, rotation, size, chamfer = score.errors[0]
    assert position < 1e-12 and rotation < 1e-6 and size < 1e-12
    assert chamfer < 0.003  # superquadric e = 0.2 vs the sharp box, sampling
    far = FittedSuperquadric(make_pose(np.eye(3), [0.6, 0.2, 0.3]), fit.sizes, *BOX_EXPONENTS,
                             ShapeClass.BOX, 0.0)
    assert score_scene(labels, labels, [far], [box], ScoreConfig(),
                       np.random.default_rng(0)).num_matched == 0


def test_recognised_shapes_equal_to_the_truth_give_the_true_errors() -> None:
    """Fed the true objects as "recognised" (shuffled, with a spurious extra one), the errors
    of the matched objects are those of the true-shape evaluation."""
    tuples = list(iter_split(DATA))[:20]
    model = StaticModel()
    scenes = []
    for i, t in enumerate(tuples):
        order = np.random.default_rng(i).permutation(t.num_objects)
        extra = make_pose(np.eye(3), [0.7, 0.3, TABLE_Z + 0.02])[None]
        objects = ObjectSet(np.concatenate([t.poses_before[order], extra]),
                            np.vstack([t.sizes[order], [0.02, 0.02, 0.02]]),
                            np.append(t.e1[order], 0.2), np.append(t.e2[order], 0.2),
                            float(t.table_z))
        matches = np.column_stack([np.arange(t.num_objects), order])
        scenes.append(RecognisedScene(objects, matches))
    truth = object_errors(model, tuples)
    seen = recognised_object_errors(model, tuples, scenes)
    assert len(seen.position_cm) == len(truth.position_cm)
    np.testing.assert_allclose(np.sort(seen.position_cm), np.sort(truth.position_cm),
                               atol=1e-9)
    np.testing.assert_allclose(np.sort(seen.symmetric_deg), np.sort(truth.symmetric_deg),
                               atol=1e-6)
    with pytest.raises(ValueError, match="recognised scenes"):
        recognised_object_errors(model, tuples, scenes[:-1])
