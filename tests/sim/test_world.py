"""Tests of the simulated cell (sim_bridge.cell.world / config / camera) on real PyBullet physics.

Independent references: the objects' exact geometry (box corners, cylinder rims) computed here
from the spec and pose; the pinhole model evaluated by hand; plain numpy statistics for the
noise. Nothing of PyBullet is mocked.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest

from sim_bridge.cell.camera import (
    add_point_noise,
    backproject_depth,
    opengl_projection_matrix,
    opengl_view_matrix,
    project_points,
)
from sim_bridge.cell.config import CameraConfig, CellConfig
from sim_bridge.cell.world import SimWorld
from sqpd_core.data.objects import ObjectSpec, ShapeClass, object_library
from sqpd_core.geometry.transforms import invert_pose, make_pose, rot_z, transform_points

pytestmark = pytest.mark.sim

CELL = CellConfig()
CAMERA = CameraConfig()
TABLE_TOP = CELL.geometry.table_z


def surface_samples(spec: ObjectSpec, pose: np.ndarray) -> np.ndarray:
    """(M, 3) points on the object's boundary in the base frame: box corners / cylinder rims."""
    if spec.shape is ShapeClass.BOX:
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        local = signs * spec.half_extents
    else:
        radius, half_height = spec.extents[0] / 2, spec.extents[2] / 2
        angles = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
        rim = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
        local = np.concatenate([np.c_[rim, np.full(360, -half_height)],
                                np.c_[rim, np.full(360, half_height)]])
    return transform_points(pose, local)


def down_looking_pose(x: float, y: float, height: float) -> np.ndarray:
    """Camera pose looking straight down from ``height`` above the table top (optical y = -y)."""
    return make_pose(np.diag([1.0, -1.0, -1.0]), [x, y, TABLE_TOP + height])


@pytest.fixture(scope="module")
def world() -> Iterator[SimWorld]:
    """One world shared by the tests that set up their own scene."""
    with SimWorld(CELL, CAMERA) as w:
        yield w


# ------------------------------------------------------------------------------ config
def test_config_rejects_bad_values_by_name() -> None:
    for kwargs, name in [({"width": 0}, "width"), ({"fx": -1.0}, "fx"),
                         ({"min_depth": 0.001}, "near_clip"), ({"max_depth": 0.4}, "max_depth"),
                         ({"point_noise_std": -0.1}, "point_noise_std"),
                         ({"hand_to_camera": np.diag([1.0, 1.0, -1.0, 1.0])}, "hand_to_camera")]:
        with pytest.raises(ValueError, match=name):
            CameraConfig(**kwargs)
    for kwargs, name in [({"time_step": 0.0}, "time_step"), ({"gravity": 9.8}, "gravity"),
                         ({"capture_joints": (0.0,) * 6}, "capture_joints"),
                         ({"min_visible_fraction": 1.5}, "min_visible_fraction"),
                         ({"table_size": (0.5, -1.0, 0.05)}, "table_size")]:
        with pytest.raises(ValueError, match=name):
            CellConfig(**kwargs)


def test_configs_are_frozen_and_hashable() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        CAMERA.fx = 1.0  # type: ignore[misc]
    camera = CameraConfig(hand_to_camera=np.eye(4))
    assert hash(camera) == hash(CameraConfig(hand_to_camera=np.eye(4)))
    np.testing.assert_array_equal(camera.hand_to_camera_matrix, np.eye(4))
    assert hash(CELL) == hash(CellConfig())


def test_intrinsics_and_frame_layout(world: SimWorld) -> None:
    K = np.array([[252.0, 0.0, 159.5], [0.0, 252.0, 143.5], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(CAMERA.intrinsics, K)
    frame = world.render_camera(down_looking_pose(0.405, 0.0, 0.7))
    assert frame.depth.shape == (288, 320) and frame.depth.dtype == np.float32
    assert frame.points.shape == (288, 320, 3) and frame.points.dtype == np.float32
    assert frame.labels.shape == (288, 320) and frame.labels.dtype == np.uint32
    np.testing.assert_array_equal(frame.camera_info_K, K)


# ------------------------------------------------------------------------ camera maths
def test_backprojection_inverts_projection() -> None:
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 2.0, size=(288, 320))
    depth[10, 20] = np.nan
    points = backproject_depth(depth, CAMERA.intrinsics)
    uv, z = project_points(points.reshape(-1, 3), CAMERA.intrinsics)
    v, u = np.mgrid[0:288, 0:320]
    valid = ~np.isnan(depth.ravel())
    np.testing.assert_allclose(uv[valid], np.c_[u.ravel(), v.ravel()][valid], atol=1e-3)
    np.testing.assert_allclose(z[valid], depth.ravel()[valid], rtol=1e-6)
    assert np.all(np.isnan(points[10, 20]))


def test_opengl_matrices_map_points_to_pixel_centres() -> None:
    """The view/projection matrices send a point of pixel (u, v) to that pixel's centre."""
    pose = make_pose(rot_z(0.3) @ np.diag([1.0, -1.0, -1.0]), [0.2, -0.1, 1.0])
    point_cam = np.array([0.1, -0.05, 0.8])
    (u, v), _ = project_points(point_cam, CAMERA.intrinsics)
    view = np.array(opengl_view_matrix(pose)).reshape(4, 4).T
    proj = np.array(opengl_projection_matrix(CAMERA.intrinsics, 320, 288, 0.01, 10.0))
    clip = proj.reshape(4, 4).T @ view @ np.r_[transform_points(pose, point_cam), 1.0]
    ndc = clip[:3] / clip[3]
    assert ndc[0] == pytest.approx(2 * (u + 0.5) / 320 - 1)
    assert ndc[1] == pytest.approx(1 - 2 * (v + 0.5) / 288)


def test_point_noise_is_the_c1_model() -> None:
    points = np.zeros((200_000, 3))
    points[0] = np.nan
    noisy = add_point_noise(points, 0.001, np.random.default_rng(1))
    offsets = np.linalg.norm(noisy[1:], axis=1)
    assert np.sqrt(np.mean(offsets**2)) == pytest.approx(0.001, rel=0.01)
    assert np.abs(noisy[1:].mean(axis=0)).max() < 1e-5  # isotropic
    assert np.all(np.isnan(noisy[0]))
    again = add_point_noise(points, 0.001, np.random.default_rng(1))
    np.testing.assert_array_equal(noisy[1:], again[1:])


# ------------------------------------------------------------------------------ worlds
def test_two_worlds_coexist_independently() -> None:
    box = object_library("known")[1]
    with SimWorld(CELL, CAMERA) as a, SimWorld(CELL, CAMERA) as b:
        a.spawn_objects([box], make_pose(np.eye(3), [0.4, 0.0, TABLE_TOP + 0.1])[None])
        a.step(60)
        b.step(10)
        assert len(a.object_ids) == 1 and b.object_ids == []
        assert a.object_poses()[0, 2, 3] < TABLE_TOP + 0.1  # it fell in a only
        assert a.sim_time == pytest.approx(0.25) and b.sim_time == pytest.approx(10 / 240)
        assert b.client.getNumBodies() == a.client.getNumBodies() - 1
        a.close()
        b.step(1)  # b outlives a
        assert not a.client.isConnected() and b.client.isConnected()


def test_spawn_clear_and_poses(world: SimWorld) -> None:
    world.clear_objects()
    specs = [object_library("unknown")[0], object_library("unknown")[9]]
    poses = np.stack([make_pose(rot_z(0.5), [0.35, 0.05, TABLE_TOP + 0.06]),
                      make_pose(rot_z(-1.0), [0.45, -0.05, TABLE_TOP + 0.05])])
    world.spawn_objects(specs, poses)
    assert world.object_specs == specs and len(world.object_ids) == 2
    np.testing.assert_allclose(world.object_poses(), poses, atol=1e-12)
    world.clear_objects()
    assert world.object_ids == [] and world.object_poses().shape == (0, 4, 4)


def test_same_seed_same_scene_bit_for_bit() -> None:
    with SimWorld(CELL, CAMERA) as a, SimWorld(CELL, CAMERA) as b, SimWorld(CELL, CAMERA) as c:
        assert a.random_drop("known", 3, np.random.default_rng(42))
        assert b.random_drop("known", 3, np.random.default_rng(42))
        assert c.random_drop("known", 3, np.random.default_rng(43))
        np.testing.assert_array_equal(a.object_poses(), b.object_poses())
        assert a.object_specs == b.object_specs and a.sim_time == b.sim_time
        a.step(100)
        b.step(100)
        np.testing.assert_array_equal(a.object_poses(), b.object_poses())
        np.testing.assert_array_equal(a.robot.joint_positions(), b.robot.joint_positions())
        different = (c.object_specs != a.object_specs
                     or not np.array_equal(c.object_poses()[:, :3, 3],
                                           a.object_poses()[:, :3, 3]))
        assert different
        rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
        pose = a.wrist_camera_pose()
        np.testing.assert_array_equal(a.render_camera(pose, rng_a).points,
                                      b.render_camera(pose, rng_b).points)
        # A scene depends on its seed only, not on what the world did before.
        assert b.random_drop("known", 3, np.random.default_rng(43))
        np.testing.assert_array_equal(b.object_poses(), c.object_poses())


@pytest.mark.parametrize("num_objects", [1, 2, 3, 4])
def test_random_drop_accepts_only_valid_scenes(world: SimWorld, num_objects: int) -> None:
    assert world.random_drop("known", num_objects, np.random.default_rng(num_objects))
    specs, poses = world.object_specs, world.object_poses()
    assert len(specs) == num_objects == len({s.name for s in specs})
    (x_min, x_max), (y_min, y_max) = CELL.workspace_bounds[:2]
    for i, (spec, pose) in enumerate(zip(specs, poses, strict=True)):
        samples = surface_samples(spec, pose)
        assert samples[:, 0].min() >= x_min and samples[:, 0].max() <= x_max
        assert samples[:, 1].min() >= y_min and samples[:, 1].max() <= y_max
        assert abs(samples[:, 2].min() - TABLE_TOP) < 0.005  # resting on the table ...
        axis = int(np.argmax(np.abs(pose[2, :3]))) if spec.shape is ShapeClass.BOX else 2
        assert abs(pose[2, axis]) > np.cos(np.radians(5.0))  # ... flat on a face ...
        height = spec.extents[axis]  # ... so its centre is half its height up: not stacked
        assert pose[2, 3] == pytest.approx(TABLE_TOP + height / 2, abs=0.005)
        assert world.client.getContactPoints(bodyA=world.object_ids[i], bodyB=world.table_id)
    labels = world.render_camera(world.wrist_camera_pose()).labels
    for i in range(num_objects):
        assert np.count_nonzero(labels == i + 1) > 30
    np.testing.assert_allclose(world.robot.joint_positions()[:7], CELL.capture_joints,
                               atol=0.01)


def test_random_drop_gives_up_and_clears(world: SimWorld) -> None:
    huge = [ObjectSpec("slab", ShapeClass.BOX, (0.6, 0.6, 0.02))]  # never fits the workspace
    assert not world.random_drop(huge, 1, np.random.default_rng(0), max_tries=2)
    assert world.object_ids == []
    with pytest.raises(ValueError, match="num_objects"):
        world.random_drop("known", 19, np.random.default_rng(0))


def test_save_restore_state(world: SimWorld) -> None:
    assert world.random_drop("known", 2, np.random.default_rng(7))
    before, t_before = world.object_poses(), world.sim_time
    state = world.save_state()
    world.client.resetBaseVelocity(world.object_ids[0], [0.5, 0.0, 0.0])
    world.step(120)
    assert not np.allclose(world.object_poses(), before)
    world.restore_state(state)
    np.testing.assert_array_equal(world.object_poses(), before)
    assert world.sim_time == t_before
    world.clear_objects()
    with pytest.raises(RuntimeError, match="same scene"):
        world.restore_state(state)
    world.remove_state(state)
    with pytest.raises(KeyError):
        world.restore_state(state)


# ----------------------------------------------------------------------------- capture
def test_capture_pose_sees_the_whole_workspace(world: SimWorld) -> None:
    world.clear_objects()
    world.robot.reset_joints(CELL.capture_joints)
    pose = world.wrist_camera_pose()
    np.testing.assert_allclose(world.capture_camera_pose(), pose, atol=1e-9)
    bounds = CELL.workspace_bounds
    corners = np.array([[x, y, z] for x in bounds[0] for y in bounds[1] for z in bounds[2]])
    uv, depth = project_points(transform_points(invert_pose(pose), corners), CAMERA.intrinsics)
    assert np.all((uv >= 0) & (uv <= [CAMERA.width - 1, CAMERA.height - 1]))
    assert np.all((depth >= CAMERA.min_depth) & (depth <= CAMERA.max_depth))
    # The rendered cloud really contains the table near each workspace corner.
    points = transform_points(pose, world.render_camera(pose).points.reshape(-1, 3))
    for x in (0.16, 0.65):  # the table is 6 mm shorter than the workspace in x
        for y in bounds[1] * 0.97:
            near = np.linalg.norm(points - [x, y, TABLE_TOP], axis=1) < 0.01
            assert np.count_nonzero(near) > 3


def test_rendered_cloud_geometry_and_labels(world: SimWorld) -> None:
    assert world.random_drop("known", 4, np.random.default_rng(11))
    pose = world.wrist_camera_pose()
    frame = world.render_camera(pose)
    points = transform_points(pose, frame.points.reshape(-1, 3))
    labels = frame.labels.ravel()
    # Table top: everything unlabelled over the inner workspace lies on z = geometry.table_z.
    table = ((labels == 0) & (points[:, 0] > 0.2) & (points[:, 0] < 0.64)
             & (np.abs(points[:, 1]) < 0.24))
    assert np.count_nonzero(table) > 10_000
    assert np.max(np.abs(points[table, 2] - TABLE_TOP)) < 0.002
    # Object points lie on their object (within the AABB of its exact geometry + 2 mm).
    for i, (spec, obj_pose) in enumerate(zip(world.object_specs, world.object_poses(),
                                             strict=True)):
        samples = surface_samples(spec, obj_pose)
        mine = points[labels == i + 1]
        assert len(mine) > 30
        assert np.all(mine >= samples.min(axis=0) - 0.002)
        assert np.all(mine <= samples.max(axis=0) + 0.002)
    # NaN exactly where depth is invalid; invalid pixels carry no label.
    invalid = np.isnan(frame.depth)
    np.testing.assert_array_equal(np.isnan(frame.points).any(axis=2), invalid)
    assert np.all(frame.labels[invalid] == 0)


def test_invalid_depth_is_nan(world: SimWorld) -> None:
    world.clear_objects()
    world.robot.reset_joints(CELL.robot.home_joints)
    sky = world.render_camera(make_pose(np.eye(3), [0.4, 0.0, 2.0]))  # looking straight up
    assert np.all(np.isnan(sky.depth)) and np.all(np.isnan(sky.points))
    assert np.all(sky.labels == 0)
    centre = (slice(94, 194), slice(110, 210))  # 100 x 100 px seeing only the table top
    too_close = world.render_camera(down_looking_pose(0.405, 0.0, 0.45))  # table at 0.45 m
    assert np.all(np.isnan(too_close.depth[centre]))
    far_enough = world.render_camera(down_looking_pose(0.405, 0.0, 0.6))
    np.testing.assert_allclose(far_enough.depth[centre], 0.6, atol=1e-4)
    high = world.render_camera(down_looking_pose(0.405, 0.0, 5.2))  # ground at 6.24 m
    np.testing.assert_allclose(high.depth[141:147, 157:163], 5.2, atol=1e-3)  # the table
    assert np.mean(np.isnan(high.depth)) > 0.5  # the ground is beyond 5.46 m
    assert np.nanmax(high.depth) <= CAMERA.max_depth


def test_noise_only_with_rng(world: SimWorld) -> None:
    world.clear_objects()
    pose = down_looking_pose(0.405, 0.0, 0.7)
    clean = world.render_camera(pose)
    np.testing.assert_array_equal(clean.points, world.render_camera(pose).points)
    noisy = world.render_camera(pose, np.random.default_rng(3))
    np.testing.assert_array_equal(noisy.depth, clean.depth)  # depth noise is off by default
    offsets = np.linalg.norm(noisy.points - clean.points, axis=2).ravel()
    assert np.sqrt(np.mean(offsets**2)) == pytest.approx(CAMERA.point_noise_std, rel=0.05)
    depth_noise = dataclasses.replace(CAMERA, depth_noise=True, point_noise_std=0.0)
    with SimWorld(CELL, depth_noise) as other:
        noisy_depth = other.render_camera(pose, np.random.default_rng(3)).depth
    on_table = np.abs(clean.depth - 0.7) < 1e-4
    sigma = CAMERA.depth_noise_base + CAMERA.depth_noise_scale * 0.7
    assert np.std((noisy_depth - clean.depth)[on_table]) == pytest.approx(sigma, rel=0.05)
