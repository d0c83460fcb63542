"""dynamics_server with the shipped SQPD-Net checkpoint, over real Fast DDS.

Every expected answer here is derived without the server's own request handling (no
parse_request, resolve_pushes or rollout in this file):

* stored poses: the golden scenes of ``tests/unit/test_golden_predictions.py`` sent as ABSOLUTE
  requests must come back as the stored SQPD-Net arrays (``tests/unit/test_golden_predictions/``);
* geometry: a push that sweeps far from every object moves nothing (up to the shipped model's
  small spurious motion, measured below); an OBJECT_RELATIVE push equals the ABSOLUTE push whose
  start this test computes by hand; and a rigid motion of the whole scene and its pushes in the
  plane (SE(2)) moves the answer by the same motion, which SQPD-Net guarantees.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sqpd_core.cell import CellGeometry
from sqpd_core.dynamics import ObjectSet
from sqpd_core.geometry import (
    make_pose,
    planar_frame,
    pose_from_pos_quat,
    pose_to_pos_quat,
    rot_z,
    wrap_angle,
    yaw_of,
)
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.conversions import superquadric_msg
from tests.unit.test_golden_predictions import BOX, CYLINDER, SCENES, TOLERANCE

pytestmark = pytest.mark.ros
TABLE_Z = CellGeometry.table_z
GOLDEN = Path(__file__).resolve().parents[1] / "unit" / "test_golden_predictions"
ABSOLUTE, RELATIVE = PredictPush.Request.ABSOLUTE, PredictPush.Request.OBJECT_RELATIVE
# Far pushes: the shipped SQPD-Net is not exactly still when the pusher passes 12 cm or more
# from every object; on this scene it predicts up to 2.5 mm and 0.54 deg of motion (measured).
FAR_MAX_M = 3e-3
FAR_MAX_DEG = 1.0


def _scene(objects: list[tuple]) -> ObjectSet:
    """objects: (x, y, yaw, half-extents, exponents), upright on the cell's table."""
    poses = np.stack([make_pose(rot_z(yaw), [x, y, TABLE_Z + size[2]])
                      for x, y, yaw, size, _ in objects])
    sizes = np.array([size for *_, size, _ in objects], dtype=np.float64)
    e = np.array([e for *_, e in objects], dtype=np.float64)
    return ObjectSet(poses, sizes, e[:, 0].copy(), e[:, 1].copy(), TABLE_Z)


THREE = _scene([(0.38, 0.03, 0.4, (0.03, 0.04, 0.025), BOX),
                (0.47, -0.05, -2.0, (0.025, 0.025, 0.04), CYLINDER),
                (0.45, 0.10, np.pi - 0.02, (0.02, 0.035, 0.03), BOX)])


@pytest.fixture
def predict(launch, ros):
    """A live sqpdnet server; ``predict(objects, frame, horizon, actions)`` -> (K, H, N, 4, 4).
    It runs in float32, the precision of the stored golden poses (the default 'auto' may pick
    bfloat16)."""
    server = launch("dynamics_server", "--ros-args", "-p", "backend:=sqpdnet",
                    "-p", "precision:=float32", "-p", f"table_z:={TABLE_Z}")
    client = ros.node.create_client(PredictPush, "/sqpd/predict_push")
    assert ros.spin_until(client.service_is_ready, 60.0), server.log()

    def _predict(objects: ObjectSet, frame: int, horizon: int, actions: np.ndarray) -> np.ndarray:
        positions, quaternions = pose_to_pos_quat(objects.poses)
        msgs = [superquadric_msg(i, positions[i], quaternions[i], objects.sizes[i],
                                 objects.e1[i], objects.e2[i]) for i in range(objects.num_objects)]
        request = PredictPush.Request(objects=msgs, action_frame=frame, horizon=horizon,
                                      actions=np.asarray(actions, dtype=np.float64).reshape(-1))
        response = ros.call(client, request)
        assert response.success, response.message
        k, h, n = response.num_sequences, response.horizon, response.num_objects
        assert (k, h, n) == (np.size(actions) // (4 * horizon), horizon, objects.num_objects)
        flat = np.asarray(response.poses).reshape(k, h, n, 7)
        return pose_from_pos_quat(flat[..., :3], flat[..., 3:])

    return _predict


def _yaw(poses: np.ndarray) -> np.ndarray:
    return yaw_of(planar_frame(poses)[..., :3, :3])


def test_the_service_answers_the_stored_golden_poses(predict) -> None:
    for name, (objects, push) in SCENES.items():
        actions = np.column_stack([push.start, push.yaw])
        got = predict(objects, ABSOLUTE, 1, actions)[:, 0]
        golden = np.load(GOLDEN / f"sqpdnet_{name}.npz")
        np.testing.assert_allclose(got[..., :3, 3], golden["position"], **TOLERANCE,
                                   err_msg=name)
        np.testing.assert_allclose(got[..., :3, :3], golden["rotation"], **TOLERANCE,
                                   err_msg=name)


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each (x, y) point to the segment a-b."""
    t = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=-1)


def test_a_push_far_from_every_object_moves_nothing(predict) -> None:
    rows = np.array([[0.20, 0.20, TABLE_Z + 0.02, np.pi / 2],
                     [0.25, -0.20, TABLE_Z + 0.02, -np.pi / 2],
                     [0.62, 0.20, TABLE_Z + 0.02, 0.0],
                     [0.20, -0.22, TABLE_Z + 0.02, np.pi],
                     [0.60, -0.20, TABLE_Z + 0.02, -0.5]])
    centres = THREE.poses[:, :2, 3]
    push = CellGeometry.push_distance
    for x, y, _, yaw in rows:  # the test's own geometry: every sweep passes >= 12 cm away
        start = np.array([x, y])
        end = start + push * np.array([np.cos(yaw), np.sin(yaw)])
        assert _segment_distance(centres, start, end).min() > 0.12
    got = predict(THREE, ABSOLUTE, 1, rows)[:, 0]
    moved = np.linalg.norm(got[..., :3, 3] - THREE.poses[:, :3, 3], axis=-1)
    turned = np.degrees(np.abs(wrap_angle(_yaw(got) - _yaw(THREE.poses))))
    assert moved.max() < FAR_MAX_M, moved
    assert turned.max() < FAR_MAX_DEG, turned

    # ... whereas a push into object 0 along its own x axis moves it by centimetres.
    c, yaw = THREE.poses[0, :2, 3], 0.4
    hit = np.array([[*(c - 0.07 * np.array([np.cos(yaw), np.sin(yaw)])), TABLE_Z + 0.02, yaw]])
    pushed = predict(THREE, ABSOLUTE, 1, hit)[0, 0]
    assert np.linalg.norm(pushed[0, :2, 3] - c) > 0.03


def test_object_relative_pushes_equal_the_absolute_pushes_computed_by_hand(predict) -> None:
    """Row (i, yaw, height, standoff) starts at centre_i - standoff * (cos yaw, sin yaw), at
    table_z + height, where centre_i is object i's *predicted* centre at that step."""
    # K = 3 sequences of H = 2 pushes: (object, yaw, height, standoff)
    rows = np.array([[[0, 0.4, 0.02, 0.06], [0, 0.4, 0.02, 0.06]],
                     [[1, np.pi / 2, 0.02, 0.06], [1, 2.0, 0.02, 0.06]],
                     [[2, np.pi - 0.02, 0.015, 0.05], [2, -np.pi + 0.3, 0.015, 0.05]]])
    relative = predict(THREE, RELATIVE, 2, rows)

    def start(centre: np.ndarray, row: np.ndarray) -> list[float]:
        _, yaw, height, standoff = row
        return [centre[0] - standoff * np.cos(yaw), centre[1] - standoff * np.sin(yaw),
                TABLE_Z + height, yaw]

    absolute_rows = np.empty_like(rows)
    for k in range(3):
        i = int(rows[k, 0, 0])
        absolute_rows[k, 0] = start(THREE.poses[i, :2, 3], rows[k, 0])
        absolute_rows[k, 1] = start(relative[k, 0, i, :2, 3], rows[k, 1])  # predicted centre
    absolute = predict(THREE, ABSOLUTE, 2, absolute_rows)
    np.testing.assert_allclose(relative, absolute, atol=1e-9)
    first = np.linalg.norm(relative[np.arange(3), 0, rows[:, 0, 0].astype(int), :2, 3]
                           - THREE.poses[rows[:, 0, 0].astype(int), :2, 3], axis=-1)
    assert first.min() > 0.03, first  # each first push really pushes its object


def test_a_planar_rigid_motion_of_the_scene_moves_the_answer_alike(predict) -> None:
    """SE(2) equivariance over the service: g . f(scene, pushes) = f(g . scene, g . pushes)."""
    phi, pivot, shift = 0.9, np.array([0.405, 0.0]), np.array([0.02, -0.03])
    g = make_pose(rot_z(phi), [*(pivot + shift - rot_z(phi)[:2, :2] @ pivot), 0.0])
    rows = np.array([[0.32, 0.03, TABLE_Z + 0.02, 0.0], [0.33, 0.05, TABLE_Z + 0.02, 0.3],
                     [0.47, -0.12, TABLE_Z + 0.02, np.pi / 2], [0.47, -0.02, TABLE_Z + 0.02,
                                                                np.pi / 2],
                     [0.55, 0.10, TABLE_Z + 0.015, np.pi], [0.50, 0.09, TABLE_Z + 0.015,
                                                             np.pi - 0.2]])
    moved_rows = rows.copy()
    moved_rows[:, :2] = rows[:, :2] @ g[:2, :2].T + g[:2, 3]
    moved_rows[:, 3] = rows[:, 3] + phi
    moved_scene = ObjectSet(g @ THREE.poses, THREE.sizes, THREE.e1, THREE.e2, TABLE_Z)

    answer = predict(THREE, ABSOLUTE, 2, rows)
    moved_answer = predict(moved_scene, ABSOLUTE, 2, moved_rows)
    np.testing.assert_allclose(moved_answer, g @ answer, **TOLERANCE)
    travel = np.linalg.norm(answer[:, -1, :, :2, 3] - THREE.poses[:, :2, 3], axis=-1)
    assert travel.max(axis=1).min() > 0.03, travel  # every sequence moves an object
