"""Golden outputs: the shipped SQPD-Net and MLP predictions on fixed scenes, to 1e-6 m / 1e-6 rad.

Any change in what the shipped networks predict (the decoding of (cos, sin) into a rotation, the
composition of the predicted motion with the pose, the features, the normalisation, the shape
alignment) shows up as a diff against the stored arrays in ``tests/unit/test_golden_predictions/``
(``<model>_<scene>.npz``: ``position`` (K, N, 3) [m] and ``rotation`` (K, N, 3, 3), base frame,
of every object after each of the scene's K pushes). The accuracy tests
(``test_shipped_artifacts.py``) say whether a change is better or worse; this one says that
something changed at all.

Scenes: six tuples of the shipped split ``tests/data/push_small`` (1 to 4 objects, boxes and
cylinders, yaws on both sides of +-pi) with their own push, and two hand-built scenes whose
objects sit at yaws within 1e-4 rad and 0.01 rad of +-pi, each with three pushes.
``tests/ros/test_dynamics_server.py`` sends the same scenes to the service and compares with the
same stored SQPD-Net arrays.

After an *intentional* change of the model or of its inputs/outputs (a re-trained checkpoint, a
new feature), regenerate and review the diff of the data files before committing them:

    python -m pytest -p no:cacheprovider tests/unit/test_golden_predictions.py --force-regen
    python -m pytest -p no:cacheprovider tests/unit/test_golden_predictions.py  # now passes
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sqpd_core.cell import CellGeometry
from sqpd_core.data.dataset import load_tuple
from sqpd_core.dynamics import ObjectSet, PushBatch, create_backend
from sqpd_core.geometry import make_pose, rot_z

SPLIT = Path(__file__).resolve().parents[1] / "data" / "push_small"
#: Tuples of the split: (file stem, what it covers).
TUPLES = {
    "000008_01": "1 box",
    "000000_06": "1 cylinder",
    "000009_09": "box + cylinder, yaws 3.14 and -3.12",
    "000006_10": "2 boxes + cylinder",
    "000003_02": "4 objects, 2 boxes 2 cylinders",
    "000011_01": "4 objects, 3 boxes 1 cylinder",
}
TOLERANCE = {"atol": 1e-6, "rtol": 0.0}  # metres for positions, unitless rotation entries
TABLE_Z = CellGeometry.table_z
BOX = (0.2, 0.2)
CYLINDER = (0.2, 1.0)


def _resting(x: float, y: float, yaw: float, size: tuple[float, float, float]) -> np.ndarray:
    """Pose of an upright object at (x, y) with ``yaw``, resting on the table."""
    return make_pose(rot_z(yaw), [x, y, TABLE_Z + size[2]])


def _hand_built(objects: list[tuple], pushes: list[tuple]) -> tuple[ObjectSet, PushBatch]:
    """objects: (x, y, yaw, half-extents, exponents); pushes: (x, y, height above table, yaw)."""
    poses = np.stack([_resting(x, y, yaw, size) for x, y, yaw, size, _ in objects])
    sizes = np.array([size for *_, size, _ in objects], dtype=np.float64)
    exponents = np.array([e for *_, e in objects], dtype=np.float64)
    scene = ObjectSet(poses, sizes, exponents[:, 0].copy(), exponents[:, 1].copy(), TABLE_Z)
    rows = np.array(pushes, dtype=np.float64)
    start = np.column_stack([rows[:, 0], rows[:, 1], TABLE_Z + rows[:, 2]])
    return scene, PushBatch(start, rows[:, 3].copy())


def golden_scenes() -> dict[str, tuple[ObjectSet, PushBatch]]:
    """Every scene of the golden test: name -> (objects, K pushes), base frame."""
    scenes = {}
    for stem in TUPLES:
        t = load_tuple(SPLIT / f"{stem}.npz")
        push = PushBatch(t.push_start[None].astype(np.float64), np.array([float(t.push_yaw)]))
        scenes[f"tuple_{stem}"] = (ObjectSet.before_push(t), push)
    # A box just below +pi and a cylinder just above -pi, pushed head-on, obliquely and at the
    # cylinder.
    scenes["yaw_near_pi"] = _hand_built(
        [(0.40, 0.02, np.pi - 1e-4, (0.03, 0.04, 0.025), BOX),
         (0.50, -0.06, -np.pi + 1e-4, (0.025, 0.025, 0.04), CYLINDER)],
        [(0.33, 0.02, 0.02, 0.0), (0.36, -0.05, 0.015, 0.6), (0.50, -0.13, 0.02, np.pi / 2)],
    )
    # Two boxes at +-(pi - 0.01) pushed along -x (yaw near pi, from either side of the cut).
    scenes["push_yaw_near_pi"] = _hand_built(
        [(0.42, 0.05, np.pi - 0.01, (0.035, 0.025, 0.03), BOX),
         (0.42, -0.06, -np.pi + 0.01, (0.03, 0.03, 0.03), BOX)],
        [(0.49, 0.05, 0.02, np.pi - 1e-3), (0.49, -0.06, 0.02, -np.pi + 1e-3),
         (0.50, -0.005, 0.02, np.pi)],
    )
    return scenes


SCENES = golden_scenes()


def predicted_arrays(model, scene: tuple[ObjectSet, PushBatch]) -> dict[str, np.ndarray]:
    """``position`` (K, N, 3) and ``rotation`` (K, N, 3, 3) after each push of ``scene``."""
    objects, push = scene
    poses = np.broadcast_to(objects.poses, (len(push.yaw), *objects.poses.shape))
    after = model.predict(np.array(poses), objects, push)
    return {"position": after[..., :3, 3], "rotation": after[..., :3, :3]}


@pytest.fixture(scope="module", params=["sqpdnet", "mlp"])
def model(request):
    return create_backend(request.param, num_threads=1, precision="float32")  # the stored values


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_predictions_match_the_stored_golden_arrays(model, scene: str, ndarrays_regression) -> None:
    arrays = predicted_arrays(model, SCENES[scene])
    ndarrays_regression.check(arrays, basename=f"{model.name}_{scene}",
                              default_tolerance=TOLERANCE)


def test_the_scenes_cover_what_they_claim() -> None:
    counts = sorted(objects.num_objects for objects, _ in SCENES.values())
    assert set(counts) == {1, 2, 3, 4}
    exponents = {(float(a), float(b)) for objects, _ in SCENES.values()
                 for a, b in zip(objects.e1, objects.e2, strict=True)}
    assert exponents == {BOX, CYLINDER}
    yaws = np.concatenate([np.arctan2(o.poses[:, 1, 0], o.poses[:, 0, 0])
                           for o, _ in SCENES.values()])
    assert (yaws > np.pi - 0.02).any() and (yaws < -np.pi + 0.02).any()


def test_every_scene_has_an_object_that_moves(model) -> None:
    """A golden scene where nothing moves would not notice a wrong rotation or composition."""
    for name, scene in SCENES.items():
        moved = np.linalg.norm(predicted_arrays(model, scene)["position"][..., :2]
                               - scene[0].poses[:, :2, 3], axis=-1)
        assert moved.max() > 0.01, name
