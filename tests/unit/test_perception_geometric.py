"""The geometric (training-free) perception path: table RANSAC, locally convex segmentation,
superquadric fitting and their metrics, on the simulator clouds of ``tests/data/push_small`` and
on synthetic clouds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sqpd_core.cell import CellGeometry
from sqpd_core.data.dataset import iter_split
from sqpd_core.data.objects import ShapeClass
from sqpd_core.perception.fitting import (
    FitConfig,
    fit_objects,
    fit_superquadric,
    footprint_rectangle,
)
from sqpd_core.perception.metrics import (
    chamfer_distance,
    position_error,
    segmentation_score,
    size_error,
)
from sqpd_core.perception.paths import perception_path
from sqpd_core.perception.segmentation import (
    GeometricSegmenter,
    SegmentationConfig,
    Segmenter,
    segment_cloud,
)
from sqpd_core.perception.table import TableConfig, fit_table, remove_table
from sqpd_core.superquadrics.sampling import sample_surface, sample_surface_normals

DATA = Path(__file__).resolve().parents[1] / "data" / "push_small"
GEOMETRY = CellGeometry()
TABLE_Z = GEOMETRY.table_z
# Where the wrist camera of the simulated cell captured push_small: about (0.06, 0.0, 0.962) m in
# the base frame (sim_bridge.cell.config, DEFAULT_CAPTURE_JOINTS). It only orients normals; a
# camera placed at (0.3, 0.0, 1.2) m gives the same mIoU to 0.01.
VIEWPOINT = np.array([0.06, 0.0, 0.962])
STRIDE = 5  # every 5th of the 200 tuples: 40 clouds, 1-4 objects (10 each)


@dataclass(frozen=True)
class PipelineRun:
    """Per-cloud segmentation scores and per-matched-object fit errors of the 40 clouds."""

    miou: np.ndarray  # (C,) float64 [-]
    count_correct: np.ndarray  # (C,) bool
    position: np.ndarray  # (O,) float64 [m], matched objects
    size: np.ndarray  # (O,) float64 [m], mean per-axis size error
    chamfer: np.ndarray  # (O,) float64 [m], fitted vs true full surface


@pytest.fixture(scope="module")
def pipeline_run() -> PipelineRun:
    items = list(iter_split(DATA))[::STRIDE]
    assert len(items) == 40
    table_config, path = TableConfig(), perception_path("geometric", table_z=TABLE_Z)
    miou, count, position, size, chamfer = [], [], [], [], []
    for item in items:
        rng = np.random.default_rng(0)
        kept, table = remove_table(item.cloud, table_config, rng=rng, height_prior=TABLE_Z)
        labels = path.segment(kept, VIEWPOINT)
        table_z = float(table.height_at(kept[:, :2].mean(axis=0, keepdims=True))[0])
        fits = path.recognize(kept, labels, table_z, rng)
        full = np.zeros(len(item.cloud), dtype=np.uint32)
        full[~table.inliers] = labels
        score = segmentation_score(item.cloud_labels, full)
        miou.append(score.miou)
        count.append(score.count_correct)
        fitted_labels = np.unique(labels[labels > 0])
        for (true_label, predicted), iou in zip(score.matches, score.iou, strict=True):
            if iou < 0.5:
                continue
            fit = fits[int(np.searchsorted(fitted_labels, predicted))]
            i = int(true_label) - 1
            position.append(position_error(fit.pose, item.poses_before[i]))
            size.append(size_error(fit.pose, fit.sizes, item.poses_before[i],
                                   item.sizes[i]).mean())
            surface_rng = np.random.default_rng(1)
            chamfer.append(chamfer_distance(
                sample_surface(fit.sizes, fit.e1, fit.e2, 500, surface_rng, pose=fit.pose),
                sample_surface(item.sizes[i], item.e1[i], item.e2[i], 500, surface_rng,
                               pose=item.poses_before[i])))
    return PipelineRun(np.array(miou), np.array(count), np.array(position), np.array(size),
                       np.array(chamfer))


def test_segmentation_on_push_small(pipeline_run: PipelineRun) -> None:
    """Table by :func:`remove_table`, then the geometric path's segmenter; ground truth =
    cloud_labels.

    Measured on these 40 clouds: mIoU 0.947, object count right in 0.90 of the clouds. Locally
    convex clustering alone (no voxel step, no join / split by fit error) scored 0.879 / 0.775;
    plain Euclidean clustering without the concave cuts 0.76 / 0.57 on 100 of the clouds.
    """
    assert pipeline_run.miou.mean() > 0.92
    assert pipeline_run.count_correct.mean() > 0.85


def test_fitting_after_segmentation_on_push_small(pipeline_run: PipelineRun) -> None:
    """The whole path (fitted table, predicted segments), objects matched with IoU >= 0.5.

    Measured on these 40 clouds (95 matched objects): position error mean 0.53 cm, median
    0.29 cm (max 8.7 cm); size error 0.31 cm; Chamfer distance to the true superquadric 0.58 cm
    (median 0.44 cm). The means are dominated by segments that hold part of a neighbour. Speed
    is measured by ``sqpd eval perception``, not here.
    """
    assert len(pipeline_run.position) >= 90
    assert pipeline_run.position.mean() < 0.008
    assert np.median(pipeline_run.position) < 0.004
    assert pipeline_run.size.mean() < 0.005
    assert pipeline_run.chamfer.mean() < 0.008


def test_fitting_on_true_segments_of_push_small() -> None:
    """The fitter alone: true segments (>= 15 points) and the true table height.

    Measured on these 40 clouds (97 objects): position error mean 0.37 cm, size 0.26 cm, Chamfer
    0.51 cm, shape class right for 0.96. The fitted table height instead of the true one (the
    preprocessing's cut leaves only the upper tail of the table noise, about 2.5 mm high) gives
    0.49 cm; without the snap to the class shape 0.49 cm (on 126 objects of 50 clouds).
    """
    position, size, chamfer, right = [], [], [], []
    for item in list(iter_split(DATA))[::STRIDE]:
        for i in range(item.num_objects):
            segment = item.cloud[item.cloud_labels == i + 1]
            if len(segment) < 15:
                continue
            fit = fit_superquadric(segment, float(item.table_z), FitConfig(),
                                   np.random.default_rng(0))
            position.append(position_error(fit.pose, item.poses_before[i]))
            size.append(size_error(fit.pose, fit.sizes, item.poses_before[i],
                                   item.sizes[i]).mean())
            surface_rng = np.random.default_rng(1)
            chamfer.append(chamfer_distance(
                sample_surface(fit.sizes, fit.e1, fit.e2, 500, surface_rng, pose=fit.pose),
                sample_surface(item.sizes[i], item.e1[i], item.e2[i], 500, surface_rng,
                               pose=item.poses_before[i])))
            right.append(int(fit.shape_class) == int(item.shape_class[i]))
    assert len(position) == 97
    assert np.mean(position) < 0.005
    assert np.mean(size) < 0.004
    assert np.mean(chamfer) < 0.007
    assert np.mean(right) > 0.93


def _visible_surface(size: np.ndarray, e1: float, e2: float, pose: np.ndarray,
                     rng: np.random.Generator) -> np.ndarray:
    """(K, 3) surface points of a superquadric that face VIEWPOINT and lie above the table."""
    points, normals = sample_surface_normals(size, e1, e2, 3000, rng, pose=pose)
    facing = np.einsum("ij,ij->i", normals, VIEWPOINT - points) > 0
    return points[facing & (points[:, 2] > TABLE_Z + 0.003)]


@settings(max_examples=15, deadline=None)
@given(yaw=st.floats(-math.pi, math.pi), box=st.booleans(),
       a1=st.floats(0.015, 0.06), a2=st.floats(0.015, 0.06), a3=st.floats(0.015, 0.08),
       x=st.floats(0.3, 0.5), y=st.floats(-0.15, 0.15))
def test_synthetic_upright_object_is_recovered(yaw: float, box: bool, a1: float, a2: float,
                                               a3: float, x: float, y: float) -> None:
    """A box or cylinder resting on the table, seen from the camera side only."""
    shape = ShapeClass.BOX if box else ShapeClass.CYLINDER
    size = np.array([a1, a2 if box else a1, a3])
    e1, e2 = (0.2, 0.2) if box else (0.2, 1.0)
    pose = np.eye(4)
    pose[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    pose[:3, 3] = (x, y, TABLE_Z + a3)
    points = _visible_surface(size, e1, e2, pose, np.random.default_rng(0))
    fit = fit_superquadric(points, TABLE_Z, FitConfig(), np.random.default_rng(0))
    assert fit.shape_class is shape
    assert position_error(fit.pose, pose) < 0.004
    assert size_error(fit.pose, fit.sizes, pose, size).max() < 0.005
    assert fit.fit_error < 0.001
    if box and abs(a1 - a2) > 0.01:  # the yaw of a non-square box, modulo its symmetry (pi)
        long_fit = fit.pose[:2, int(np.argmax(fit.sizes[:2]))]
        long_true = pose[:2, int(np.argmax(size[:2]))]
        assert abs(long_fit @ long_true) > math.cos(math.radians(5))


def test_footprint_rectangle_of_a_rotated_rectangle() -> None:
    rng = np.random.default_rng(3)
    local = rng.uniform([-0.05, -0.02], [0.05, 0.02], size=(500, 2))
    local = np.concatenate([local, [[-0.05, -0.02], [0.05, -0.02], [0.05, 0.02], [-0.05, 0.02]]])
    yaw = 0.4
    rotation = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    centre, angle, half = footprint_rectangle(local @ rotation.T + [0.4, 0.1])
    np.testing.assert_allclose(centre, [0.4, 0.1], atol=1e-9)
    np.testing.assert_allclose(sorted(half), [0.02, 0.05], atol=1e-9)
    assert min(abs(angle - yaw), abs(angle - (yaw + math.pi / 2) % (math.pi / 2))) < 1e-9


def _box_side_and_few_table_points(rng: np.random.Generator, tilt: float) -> np.ndarray:
    """40 table points (tilted by ``tilt`` [rad] about y) and 400 points of a box's side face."""
    xy = rng.uniform([0.3, -0.1], [0.5, 0.1], size=(40, 2))
    table = np.column_stack([xy, TABLE_Z + math.tan(tilt) * (xy[:, 0] - 0.4)
                             + rng.normal(0, 0.0003, 40)])
    side = np.column_stack([np.full(400, 0.42) + rng.normal(0, 0.0003, 400),
                            rng.uniform(-0.05, 0.05, 400),
                            rng.uniform(TABLE_Z + 0.002, TABLE_Z + 0.012, 400)])
    return np.concatenate([table, side])


def test_table_is_found_among_few_points_and_not_a_side_face() -> None:
    """40 table points next to 400 side-face points inside the height band: the (vertical) face
    has more inliers and is rejected; the table is found, not the prior."""
    points = _box_side_and_few_table_points(np.random.default_rng(4), tilt=0.0)
    fit = fit_table(points, TableConfig(), rng=np.random.default_rng(0), height_prior=TABLE_Z)
    assert not fit.used_prior
    assert fit.plane[2] > math.cos(math.radians(1))
    assert abs(float(fit.height_at(np.array([[0.4, 0.0]]))[0]) - TABLE_Z) < 0.001
    assert fit.inliers[:40].all()
    again = fit_table(points, TableConfig(), rng=np.random.default_rng(0),
                      height_prior=TABLE_Z)
    np.testing.assert_array_equal(again.plane, fit.plane)


@settings(max_examples=10, deadline=None)
@given(tilt=st.floats(math.radians(8), math.radians(40)), seed=st.integers(0, 1000))
def test_tilted_plane_is_not_the_table(tilt: float, seed: int) -> None:
    points = _box_side_and_few_table_points(np.random.default_rng(seed), tilt)
    fit = fit_table(points, TableConfig(), rng=np.random.default_rng(seed), height_prior=TABLE_Z)
    assert fit.used_prior
    np.testing.assert_array_equal(fit.plane, [0.0, 0.0, 1.0, -TABLE_Z])
    with pytest.raises(ValueError, match="no near-horizontal"):
        fit_table(points, TableConfig(), rng=np.random.default_rng(seed), height_prior=None)


def _box_faces(centre: tuple[float, float], half: tuple[float, float, float],
               rng: np.random.Generator) -> np.ndarray:
    """(K, 3) points, 1 per 4 mm^2 [m], on the faces of an axis-aligned box on the table that
    face VIEWPOINT (sharp edges, unlike a superquadric with e = 0.2)."""
    middle = np.array([centre[0], centre[1], TABLE_Z + half[2]])
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            normal = np.zeros(3)
            normal[axis] = sign
            face_centre = middle + normal * half[axis]
            if (axis == 2 and sign < 0) or normal @ (VIEWPOINT - face_centre) <= 0:
                continue
            count = int(np.prod([2 * half[k] for k in range(3) if k != axis]) / 4e-6)
            local = rng.uniform(-1.0, 1.0, size=(count, 3)) * half
            local[:, axis] = sign * half[axis]
            faces.append(middle + local)
    return np.concatenate(faces)


def test_touching_objects_of_different_heights_are_two_segments() -> None:
    """A 4 cm and an 8 cm tall box 3 mm apart (under the 6 mm cluster radius; the taller one's
    face hidden by the lower one is left out): Euclidean clustering gives one cluster, the
    concave step between them splits it. Known limitation, measured on these synthetic faces:
    with a gap under 3 mm, or with the taller box wider than the lower one (its exposed face
    then meets the lower box's corner), the PCA normals near the crease blend both faces and
    the two stay one segment."""
    rng = np.random.default_rng(5)
    first = _box_faces((0.38, 0.0), (0.02, 0.03, 0.02), rng)
    second = _box_faces((0.423, 0.0), (0.02, 0.02, 0.04), rng)
    hidden = (second[:, 0] < 0.403 + 1e-9) & (second[:, 2] < TABLE_Z + 0.04) \
        & (np.abs(second[:, 1]) < 0.03)
    second = second[~hidden]
    cloud = np.concatenate([first, second])
    true_labels = np.repeat([1, 2], [len(first), len(second)])
    segmenter: Segmenter = GeometricSegmenter(SegmentationConfig(), VIEWPOINT)
    score = segmentation_score(true_labels, segmenter.segment(cloud))
    assert score.count_correct and score.miou > 0.9
    no_cuts = SegmentationConfig(concave_tolerance=1.0)
    assert len(np.unique(segment_cloud(cloud, VIEWPOINT, no_cuts))) == 1


def test_empty_input_gives_empty_results() -> None:
    empty = np.zeros((0, 3))
    kept, fit = remove_table(empty, TableConfig(), rng=np.random.default_rng(0),
                             height_prior=TABLE_Z)
    assert kept.shape == (0, 3) and fit.used_prior and fit.inliers.shape == (0,)
    labels = segment_cloud(empty, VIEWPOINT, SegmentationConfig())
    assert labels.shape == (0,) and labels.dtype == np.uint32
    assert fit_objects(empty, labels, TABLE_Z, FitConfig(), np.random.default_rng(0)) == []
    assert segmentation_score(labels, labels).miou == 1.0
    with pytest.raises(ValueError, match="K >= 4"):
        fit_superquadric(np.zeros((3, 3)), TABLE_Z, FitConfig(), np.random.default_rng(0))


def test_segmentation_score_matches_by_iou_not_by_label_value() -> None:
    truth = np.array([0, 1, 1, 1, 2, 2, 2, 2])
    assert segmentation_score(truth, np.array([0, 2, 2, 2, 1, 1, 1, 1])).miou == 1.0
    # Object 2 loses a point to object 1: IoUs 3/4 and 3/4... and a spurious third object.
    score = segmentation_score(truth, np.array([0, 1, 1, 1, 1, 2, 2, 3]))
    np.testing.assert_allclose(sorted(score.iou), [0.5, 0.75])
    np.testing.assert_allclose(score.miou, 1.25 / 3)
    assert not score.count_correct


def test_chamfer_and_size_errors() -> None:
    a = np.random.default_rng(6).normal(size=(200, 3))
    assert chamfer_distance(a, a) == 0.0
    assert chamfer_distance(a, a + [0.0, 0.0, 0.01]) == pytest.approx(0.01, abs=1e-3)
    # The same box with its body axes permuted (rotated by 90 deg about z) has no size error.
    turned = np.eye(4)
    turned[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]
    np.testing.assert_allclose(size_error(turned, np.array([0.02, 0.05, 0.03]), np.eye(4),
                                          np.array([0.05, 0.02, 0.03])), 0.0)
    np.testing.assert_allclose(size_error(np.eye(4), np.array([0.02, 0.05, 0.03]), np.eye(4),
                                          np.array([0.05, 0.02, 0.03])), [0.03, 0.03, 0.0])
