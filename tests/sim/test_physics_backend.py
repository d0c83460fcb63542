"""The ``pybullet`` dynamics backend (sim_bridge.physics_dynamics) on real PyBullet physics.

Expected outcomes are physical, not recorded: a push whose pusher sweeps past every object leaves
them where they were; a push into a box moves it forward along the push, by less than the 10 cm
push and more than 1 cm; the table is built at the scene's ``table_z``, so lifting the whole
scene (table, objects, push) by dz lifts the answer by dz; and on tuples of the shipped split the
physics baseline beats the no-motion baseline on position, as it does on the paper-scale splits.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sqpd_core.cell import CellGeometry
from sqpd_core.data.dataset import iter_split
from sqpd_core.dynamics import ObjectSet, PushBatch, create_backend
from sqpd_core.dynamics.evaluation import evaluate_models
from sqpd_core.geometry import make_pose, planar_frame, rot_z, wrap_angle, yaw_of

pytestmark = pytest.mark.sim

SPLIT = Path(__file__).resolve().parents[1] / "data" / "push_small"
TABLE_Z = CellGeometry.table_z
PUSH = CellGeometry.push_distance
BOX = (0.2, 0.2)
CYLINDER = (0.2, 1.0)


@pytest.fixture(scope="module")
def physics():
    return create_backend("pybullet")


def _scene(objects: list[tuple], table_z: float = TABLE_Z) -> ObjectSet:
    """objects: (x, y, yaw, half-extents, exponents), resting upright on the table."""
    poses = np.stack([make_pose(rot_z(yaw), [x, y, table_z + size[2]])
                      for x, y, yaw, size, _ in objects])
    sizes = np.array([size for *_, size, _ in objects], dtype=np.float64)
    exponents = np.array([e for *_, e in objects], dtype=np.float64)
    return ObjectSet(poses, sizes, exponents[:, 0].copy(), exponents[:, 1].copy(), table_z)


def _push(x: float, y: float, height: float, yaw: float, table_z: float = TABLE_Z) -> PushBatch:
    return PushBatch(np.array([[x, y, table_z + height]]), np.array([yaw]))


def _yaw(poses: np.ndarray) -> np.ndarray:
    return yaw_of(planar_frame(poses)[..., :3, :3])


def test_a_push_that_misses_every_object_moves_nothing(physics) -> None:
    scene = _scene([(0.40, 0.05, 0.3, (0.025, 0.025, 0.025), BOX),
                    (0.50, 0.12, 0.0, (0.02, 0.02, 0.04), CYLINDER)])
    # The pusher (2.2 cm wide) sweeps x 0.30 -> 0.40 at y = -0.10: > 10 cm from both objects.
    after = physics.predict(scene.poses[None], scene, _push(0.30, -0.10, 0.02, 0.0))[0]
    np.testing.assert_allclose(after[:, :2, 3], scene.poses[:, :2, 3], atol=1e-3)
    # Objects settle on PyBullet's collision margin, about 1 mm above their nominal rest height.
    np.testing.assert_allclose(after[:, 2, 3], scene.poses[:, 2, 3], atol=2e-3)
    assert np.degrees(np.abs(wrap_angle(_yaw(after) - _yaw(scene.poses)))).max() < 0.5


@pytest.mark.parametrize("yaw", [0.0, 0.5, -2.6])
def test_a_push_into_a_box_moves_it_forward_by_a_plausible_amount(physics, yaw: float) -> None:
    direction = np.array([np.cos(yaw), np.sin(yaw)])
    centre = np.array([0.40, 0.0])
    scene = _scene([(*centre, yaw, (0.025, 0.025, 0.025), BOX)])  # a 5 cm cube facing the push
    start = centre - (0.025 + 0.01 + 0.01) * direction  # 1 cm gap to the pusher's front face
    after = physics.predict(scene.poses[None], scene, _push(*start, 0.02, yaw))[0]
    moved = after[0, :2, 3] - centre
    along = float(moved @ direction)
    assert 0.01 < along < PUSH, along
    assert abs(float(moved @ [-direction[1], direction[0]])) < 0.25 * along  # mostly forward
    assert after[0, 2, 3] == pytest.approx(TABLE_Z + 0.025, abs=2e-3)  # still on the table


def test_the_table_height_travels_with_the_scene(physics) -> None:
    dz = 0.15
    objects = [(0.40, 0.0, 0.2, (0.025, 0.03, 0.025), BOX),
               (0.47, 0.03, 0.0, (0.02, 0.02, 0.035), CYLINDER)]
    low, high = _scene(objects), _scene(objects, TABLE_Z + dz)
    after_low = physics.predict(low.poses[None], low, _push(0.345, 0.0, 0.02, 0.0))[0]
    after_high = physics.predict(high.poses[None], high,
                                 _push(0.345, 0.0, 0.02, 0.0, TABLE_Z + dz))[0]
    assert np.linalg.norm(after_low[:, :2, 3] - low.poses[:, :2, 3], axis=-1).max() > 0.01
    np.testing.assert_allclose(after_high[:, :3, 3], after_low[:, :3, 3] + [0.0, 0.0, dz],
                               atol=1e-3)
    assert np.degrees(np.abs(wrap_angle(_yaw(after_high) - _yaw(after_low)))).max() < 0.5


def test_physics_beats_no_motion_on_position_on_split_tuples(physics) -> None:
    tuples = list(iter_split(SPLIT))[::10]  # 20 tuples, fixed, spread over the split
    assert {t.num_objects for t in tuples} == {1, 2, 3, 4}
    report = evaluate_models({"pybullet": physics, "static": create_backend("static")},
                             tuples)["models"]
    assert report["pybullet"]["pos_err_cm"] < report["static"]["pos_err_cm"]
