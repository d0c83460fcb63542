"""sqpd_core.perception.pipeline on synthetic organized camera clouds: a table (with 1 mm noise)
and boxes seen by a camera looking down at the workspace."""

from __future__ import annotations

import numpy as np
import pytest

from sqpd_core.cell import CellGeometry
from sqpd_core.geometry import invert_pose, make_pose
from sqpd_core.perception.pipeline import (
    PipelineConfig,
    camera_to_base,
    dense_mask,
    preprocess_scene,
)

GEOMETRY = CellGeometry()
CONFIG = PipelineConfig(geometry=GEOMETRY)
# Camera 0.6 m above the workspace centre, optical z pointing down (x right, y down).
CAMERA = make_pose(np.diag([1.0, -1.0, -1.0]),
                   [*GEOMETRY.workspace_center, GEOMETRY.table_z + 0.6])


def _scene(boxes: list[tuple[float, float, float, float]], table_z: float = GEOMETRY.table_z,
           seed: int = 0, shape: tuple[int, int] = (120, 160)) -> np.ndarray:
    """(H, W, 3) float32 organized cloud in the camera frame [m]: a table at ``table_z`` over
    0.8 x 0.8 m around the workspace, box tops (cx, cy, half size, height) [m] standing on it,
    1 mm noise, a NaN border of one pixel."""
    rng = np.random.default_rng(seed)
    h, w = shape
    cx, cy = GEOMETRY.workspace_center
    x, y = np.meshgrid(np.linspace(cx - 0.4, cx + 0.4, w), np.linspace(cy - 0.4, cy + 0.4, h))
    z = np.full_like(x, table_z)
    for bx, by, half, height in boxes:
        top = (np.abs(x - bx) <= half) & (np.abs(y - by) <= half)
        z[top] = table_z + height
    base = np.stack([x, y, z], axis=-1) + rng.normal(0.0, 0.001, size=(h, w, 3))
    T = invert_pose(CAMERA)
    cloud = (base @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    cloud[0], cloud[-1], cloud[:, 0], cloud[:, -1] = np.nan, np.nan, np.nan, np.nan
    return cloud


def _inside_workspace(points: np.ndarray) -> bool:
    (x0, x1), (y0, y1), (z0, z1) = GEOMETRY.workspace_bounds
    return bool(np.all((points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0)
                       & (points[:, 1] <= y1) & (points[:, 2] >= z0) & (points[:, 2] <= z1)))


def test_object_points_only_exactly_2048() -> None:
    cloud = _scene([(0.35, 0.08, 0.05, 0.05), (0.50, -0.10, 0.06, 0.08)])
    scene = preprocess_scene(cloud, CAMERA, CONFIG, np.random.default_rng(0))
    assert scene.has_objects and scene.reason == ""
    assert scene.points.shape == (2048, 3) and scene.points.dtype == np.float32
    assert _inside_workspace(scene.points)
    # on a box top (5 cm or 8 cm above the table, 1 mm noise) but for the few table points whose
    # noise lifts them over the 3 mm removal margin; none on or under the table
    heights = scene.points[:, 2] - GEOMETRY.table_z
    on_boxes = (np.abs(heights - 0.05) < 0.006) | (np.abs(heights - 0.08) < 0.006)
    assert on_boxes.mean() > 0.95
    assert heights.min() > CONFIG.table.removal_margin - 1e-3
    assert not scene.table.used_prior
    np.testing.assert_allclose(scene.table.plane, [0, 0, 1, -GEOMETRY.table_z], atol=1e-3)


def test_same_seed_same_points() -> None:
    cloud = _scene([(0.40, 0.05, 0.03, 0.05)])
    a = preprocess_scene(cloud, CAMERA, CONFIG, np.random.default_rng(7))
    b = preprocess_scene(cloud, CAMERA, CONFIG, np.random.default_rng(7))
    np.testing.assert_array_equal(a.points, b.points)


def test_few_object_points_are_resampled_up_to_2048() -> None:
    # an 8 x 8 cm box top: 16 x 16 pixels of this 5 mm grid (coarser than the camera's ~2.5 mm)
    cloud = _scene([(0.40, 0.0, 0.02, 0.03)])
    scene = preprocess_scene(cloud, CAMERA, CONFIG, np.random.default_rng(0))
    assert 10 <= scene.object_points < 2048
    assert scene.points.shape == (2048, 3)
    assert np.mean(np.abs(scene.points[:, 2] - GEOMETRY.table_z - 0.03) < 0.006) > 0.5


def test_stray_returns_are_dropped_before_resampling() -> None:
    """A line of isolated points (flying pixels at a depth edge, 8 mm apart) goes; the box stays."""
    cloud = _scene([(0.40, 0.0, 0.03, 0.05)])
    stray = np.column_stack([np.linspace(0.30, 0.36, 8), np.full(8, 0.1),
                             np.linspace(0.30, 0.33, 8)])
    T = invert_pose(CAMERA)
    cloud[1, 1:9] = (stray @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    scene = preprocess_scene(cloud, CAMERA, CONFIG, np.random.default_rng(0))
    assert np.abs(scene.points[:, 1] - 0.1).min() > 0.02  # no resampled copy of the line
    assert np.mean(np.abs(scene.points[:, 2] - GEOMETRY.table_z - 0.05) < 0.006) > 0.95
    assert dense_mask(stray, CONFIG.outlier_radius, CONFIG.outlier_neighbours).sum() == 0


def test_the_table_is_found_off_the_prior() -> None:
    """A table 6 mm above the cell's height: RANSAC finds it, its points go, the box stays."""
    table_z = GEOMETRY.table_z + 0.006
    cloud = _scene([(0.40, 0.05, 0.05, 0.05)], table_z=table_z)
    scene = preprocess_scene(cloud, CAMERA, CONFIG, np.random.default_rng(0))
    assert not scene.table.used_prior
    assert abs(-scene.table.plane[3] - table_z) < 1e-3
    assert np.mean(np.abs(scene.points[:, 2] - table_z - 0.05) < 0.006) > 0.95


@pytest.mark.parametrize("cloud", [
    _scene([]),  # a bare table
    np.full((20, 30, 3), np.nan, dtype=np.float32),  # no return at all
    np.zeros((0, 3), dtype=np.float32),  # nothing
], ids=["bare-table", "all-nan", "empty"])
def test_no_objects_is_a_result_not_an_error(cloud: np.ndarray) -> None:
    scene = preprocess_scene(cloud, CAMERA, CONFIG, np.random.default_rng(0))
    assert not scene.has_objects
    assert scene.points.shape == (0, 3)
    assert scene.reason.startswith("no objects")


def test_camera_to_base_drops_invalid_points_and_moves_the_rest() -> None:
    cloud = np.array([[[0.0, 0.0, 1.0], [np.nan, np.nan, np.nan]]], dtype=np.float32)
    np.testing.assert_allclose(camera_to_base(cloud, CAMERA),
                               [[*GEOMETRY.workspace_center, GEOMETRY.table_z - 0.4]])
    with pytest.raises(ValueError, match="expected"):
        camera_to_base(np.zeros((4, 2), dtype=np.float32), CAMERA)
    with pytest.raises(ValueError, match="base_to_camera"):
        camera_to_base(cloud, np.eye(3))


@pytest.mark.parametrize(("field", "value"), [
    ("crop_below_table", -0.1), ("num_points", 0), ("min_object_points", 0),
    ("max_fit_points", 5)])
def test_config_is_validated(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        PipelineConfig(**{field: value})
