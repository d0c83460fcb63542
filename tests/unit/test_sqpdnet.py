"""SQPD-Net and its baseline: features, shape alignment, equivariance, checkpoints, training.

The networks here are untrained (seeded random init) unless a test trains one; the synthetic push
tuples follow a simple analytic rule (objects ahead of the pusher slide along the push and turn
with their lateral offset). They test the mechanics only, not what a model learns from physics.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from sqpd_core.data.dataset import PushTuple, iter_split, save_tuple
from sqpd_core.data.objects import ShapeClass
from sqpd_core.dynamics import ObjectSet, PushBatch, create_backend
from sqpd_core.dynamics.augmentation import augment
from sqpd_core.dynamics.checkpoints import shipped_checkpoint
from sqpd_core.dynamics.dataset import PushSampleDataset
from sqpd_core.dynamics.evaluation import evaluate_model
from sqpd_core.dynamics.features import (
    BOX_E2_THRESHOLD,
    EXPONENTS,
    FEATURE_DIM,
    POSE,
    SHAPE,
    VALID,
    FeatureFrame,
    align_shapes,
    apply_motion,
    encode_scene,
    motion_labels,
    shape_class_from_exponents,
)
from sqpd_core.dynamics.finetune import FinetuneConfig, run_study
from sqpd_core.dynamics.loss import push_loss
from sqpd_core.dynamics.sqpdnet import (
    LearnedDynamics,
    MLPDynamics,
    Normalization,
    SQPDNet,
    checkpoint_payload,
    load_model,
    predict_scene_motion,
    save_checkpoint,
)
from sqpd_core.dynamics.static import StaticModel
from sqpd_core.dynamics.training import BEST_CHECKPOINT, LAST_CHECKPOINT, TrainConfig, train
from sqpd_core.geometry import (
    make_pose,
    matrix_to_quat,
    planar_frame,
    pose_from_pos_quat,
    rot_z,
    se2_pose,
    so3_exp,
    wrap_angle,
    yaw_of,
)
from sqpd_core.superquadrics import implicit_function, sample_surface

TABLE_Z = 0.243  # non-zero, to catch heights measured from the world origin
FLIP = so3_exp([np.pi, 0.0, 0.0])  # upside down


def _net(cls: type, seed: int = 0) -> torch.nn.Module:
    torch.manual_seed(seed)
    return cls()


def _model(cls: type = SQPDNet, seed: int = 0) -> LearnedDynamics:
    """An untrained model; unit-free normalisation keeps its random outputs at ~0.1 m."""
    return LearnedDynamics(_net(cls, seed), Normalization.identity())


def _tricky_scene() -> ObjectSet:
    """Boxes upright / on a side / upside down / leaning; cylinders upright / tilted / flipped."""
    rotations = [
        rot_z(0.3),                                   # box, upright
        rot_z(0.7) @ so3_exp([np.pi / 2, 0.0, 0.0]),  # box on its side (body y up)
        FLIP @ rot_z(-1.2),                           # box upside down
        so3_exp([0.3, 0.5, 0.0]),                     # box leaning on an edge
        rot_z(2.0),                                   # cylinder, upright
        so3_exp([0.0, 0.4, 0.0]) @ rot_z(1.0),        # cylinder, tilted
        FLIP @ rot_z(0.5),                            # cylinder, upside down
    ]
    xy = [(0.40, 0.00), (0.47, 0.06), (0.33, -0.08), (0.50, -0.07), (0.36, 0.09),
          (0.55, 0.02), (0.44, -0.13)]
    poses = np.stack([make_pose(R, [x, y, TABLE_Z + 0.03])
                      for R, (x, y) in zip(rotations, xy, strict=True)])
    sizes = np.array([[0.03, 0.045, 0.02], [0.05, 0.02, 0.03], [0.028, 0.03, 0.04],
                      [0.02, 0.04, 0.06], [0.03, 0.03, 0.05], [0.02, 0.02, 0.065],
                      [0.04, 0.04, 0.02]])
    e2 = np.array([0.2, 0.2, 0.2, 0.2, 1.0, 1.0, 1.0])
    return ObjectSet(poses, sizes, np.full(7, 0.2), e2, TABLE_Z)


def _rotation_error(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between rotation matrices; accurate for small angles."""
    return 2.0 * np.arcsin(np.clip(np.linalg.norm(Ra - Rb, axis=(-2, -1)) / np.sqrt(8.0), 0, 1))


def _equivariance_deviation(model: LearnedDynamics, n_transforms: int) -> tuple[float, float]:
    """Max deviation of f(C scene, C push) from C f(scene, push) over random planar C."""
    rng = np.random.default_rng(7)
    objects = _tricky_scene()
    start, yaw = np.array([0.30, 0.01, TABLE_Z + 0.02]), 0.15
    theta = rng.uniform(-np.pi, np.pi, n_transforms)
    C = se2_pose(rng.uniform(-2.0, 2.0, n_transforms), rng.uniform(-2.0, 2.0, n_transforms), theta)
    poses = np.concatenate([objects.poses[None], C[:, None] @ objects.poses[None]])
    starts = np.concatenate([start[None], C[:, :3, :3] @ start + C[:, :3, 3]])
    predicted = model.predict(poses, objects, PushBatch(starts, np.r_[yaw, yaw + theta]))
    base, moved = predicted[0], predicted[1:]
    assert np.abs(base[:, :2, 3] - objects.poses[:, :2, 3]).max() > 1e-3  # not a no-op
    expected = C[:, None] @ base[None]
    position = np.abs(moved[..., :3, 3] - expected[..., :3, 3]).max()
    rotation = _rotation_error(moved[..., :3, :3], expected[..., :3, :3]).max()
    return float(position), float(rotation)


# --- shape classes and alignment ---------------------------------------------------------------


def test_shape_class_is_decided_on_e2_with_a_wide_margin() -> None:
    rng = np.random.default_rng(0)
    e_box = rng.uniform(0.1, 0.3, (2, 1000))  # 0.2 +- 0.1, e1 and e2 independent
    assert np.all(shape_class_from_exponents(*e_box) == ShapeClass.BOX)
    e_cyl = np.stack([rng.uniform(0.1, 0.3, 1000), rng.uniform(0.7, 1.3, 1000)])
    assert np.all(shape_class_from_exponents(*e_cyl) == ShapeClass.CYLINDER)
    # The reference rule |e1 - e2| < 0.01 would call most of these noisy boxes cylinders.
    assert np.mean(np.abs(e_box[0] - e_box[1]) < 0.01) < 0.1
    edge = shape_class_from_exponents([0.2, 0.2], [BOX_E2_THRESHOLD - 1e-9, BOX_E2_THRESHOLD])
    assert edge.tolist() == [ShapeClass.BOX, ShapeClass.CYLINDER]


def test_box_alignment_picks_vertical_z_and_push_x_and_keeps_the_surface() -> None:
    rng = np.random.default_rng(1)
    n = 500
    R = Rotation.random(n, rng=rng).as_matrix()
    poses = make_pose(R, rng.uniform(-0.5, 0.5, (n, 3)))
    sizes = rng.uniform(0.01, 0.08, (n, 3))
    yaw = rng.uniform(-np.pi, np.pi, n)
    v = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    aligned = align_shapes(poses, sizes, np.full(n, ShapeClass.BOX), v)
    Ra = aligned.poses[:, :3, :3]
    np.testing.assert_allclose(np.linalg.det(Ra), 1.0, atol=1e-12)
    np.testing.assert_allclose(Ra[:, 2, 2], np.abs(R[:, 2, :]).max(axis=1), atol=0)  # z up
    along = np.einsum("nm,nmk->nk", v, Ra[:, :2, :])
    assert np.all(along[:, 0] >= 0.0) and np.all(along[:, 0] >= np.abs(along[:, 1]))
    np.testing.assert_array_equal(aligned.poses[:, :3, 3], poses[:, :3, 3])
    # The pose and the permuted sizes travel together: identical world extents ...
    np.testing.assert_allclose(np.abs(Ra) @ aligned.sizes[..., None],
                               np.abs(R) @ sizes[..., None], atol=1e-15)
    # ... and surface points of the aligned superquadric lie on the original one.
    for i in range(20):
        points = sample_surface(aligned.sizes[i], 0.2, 0.2, 64, rng, pose=aligned.poses[i])
        f = implicit_function(points, sizes[i], 0.2, 0.2, pose=poses[i])
        np.testing.assert_allclose(f, 1.0, rtol=1e-6)
    np.testing.assert_allclose(aligned.restore(aligned.poses), poses, atol=0)


def test_cylinder_alignment_keeps_the_symmetry_axis_up() -> None:
    rng = np.random.default_rng(2)
    n = 500
    R = Rotation.random(n, rng=rng).as_matrix()
    poses = make_pose(R, np.zeros(3))
    sizes = np.column_stack([np.full(n, 0.03), np.full(n, 0.031), rng.uniform(0.02, 0.1, n)])
    v = np.array([np.cos(0.4), np.sin(0.4)])
    aligned = align_shapes(poses, sizes, np.full(n, ShapeClass.CYLINDER), v)
    Ra = aligned.poses[:, :3, :3]
    np.testing.assert_allclose(Ra[:, :, 2], np.sign(R[:, 2:3, 2]) * R[:, :, 2], atol=0)
    assert np.all(Ra[:, 2, 2] >= 0.0)
    np.testing.assert_array_equal(aligned.sizes[:, 2], sizes[:, 2])
    np.testing.assert_allclose(np.sort(aligned.sizes[:, :2], axis=1), sizes[:, :2], atol=0)
    along = np.einsum("m,nmk->nk", v, Ra[:, :2, :])
    assert np.all(along[:, 0] >= 0.0) and np.all(along[:, 0] >= np.abs(along[:, 1]))


@pytest.mark.parametrize("frame", list(FeatureFrame))
def test_labels_use_the_axes_chosen_before_the_push(frame: FeatureFrame) -> None:
    """A box turning by 60 deg during a push along x keeps its label frame: dtheta = +60 deg.

    Aligning the pose after the push on its own would pick another x axis (the one now closer
    to the push direction) and give -30 deg.
    """
    before = make_pose(rot_z(0.0), [0.4, 0.0, TABLE_Z + 0.02])[None]
    after = make_pose(rot_z(np.radians(60.0)), [0.45, 0.01, TABLE_Z + 0.02])[None]
    sizes, cls, v = np.array([[0.03, 0.04, 0.02]]), np.array([ShapeClass.BOX]), np.array([1.0, 0])
    aligned = align_shapes(before, sizes, cls, v)
    labels = motion_labels(aligned.poses, aligned.apply(after), frame)
    np.testing.assert_allclose(np.degrees(labels[0, 2]), 60.0, atol=1e-9)
    independent = align_shapes(after, sizes, cls, v)
    assert np.degrees(yaw_of(independent.poses[0, :3, :3])) == pytest.approx(-30.0)
    # Composition inverts the labels, back in the caller's (unaligned) body frame.
    np.testing.assert_allclose(apply_motion(aligned, labels, frame), after, atol=1e-12)


# --- the network inputs --------------------------------------------------------------------------


def test_encoding_is_continuous_where_a_quaternion_flips_sign() -> None:
    """Relative yaw +-(pi - eps): the quaternion jumps (w >= 0 canonical), the 6-D encoding not."""
    eps = 1e-3
    ego = make_pose(np.eye(3), [0.4, 0.0, TABLE_Z + 0.02])
    columns, quats = [], []
    for yaw in (np.pi - eps, -np.pi + eps):
        other = make_pose(rot_z(yaw), [0.5, 0.0, TABLE_Z + 0.02])
        poses = np.stack([ego, other])[None]
        features, _ = encode_scene(poses, np.full((1, 2, 3), 0.03), np.full((1, 2, 2), 1.0),
                                   np.full((1, 2), ShapeClass.CYLINDER), [[0.3, 0.0, TABLE_Z]],
                                   [0.0], TABLE_Z)
        columns.append(features.objects[0, 0, 1].numpy())
        quats.append(matrix_to_quat(rot_z(yaw)))
    assert np.abs(quats[0] - quats[1]).max() > 1.9
    assert np.abs(columns[0] - columns[1]).max() < 3 * eps


def test_encoding_heights_are_measured_from_the_table() -> None:
    poses = make_pose(np.eye(3), [0.4, 0.1, TABLE_Z + 0.025])[None, None]
    for frame in FeatureFrame:
        features, _ = encode_scene(poses, np.full((1, 1, 3), 0.025), np.full((1, 1, 2), 0.2),
                                   np.zeros((1, 1), int), [[0.3, 0.1, TABLE_Z + 0.01]], [0.0],
                                   TABLE_Z, frame=frame)
        assert features.objects.shape == (1, 1, 1, FEATURE_DIM)
        assert features.objects[0, 0, 0, 3].item() == pytest.approx(0.025, abs=1e-7)
        assert features.action[0, 0, 2].item() == pytest.approx(0.01, abs=1e-7)


# --- equivariance and invariances ---------------------------------------------------------------


def test_sqpdnet_is_se2_equivariant_for_tilted_and_flipped_objects() -> None:
    position, rotation = _equivariance_deviation(_model(SQPDNet), n_transforms=1000)
    assert position <= 1e-5
    assert rotation <= 1e-4


def test_the_world_frame_baseline_is_not_equivariant() -> None:
    position, rotation = _equivariance_deviation(_model(MLPDynamics), n_transforms=1000)
    assert position > 1e-2  # >> the 1e-5 m tolerance SQPD-Net meets
    assert rotation > 1e-3


def test_quaternion_sign_does_not_change_the_prediction() -> None:
    objects = _tricky_scene()
    quats = matrix_to_quat(objects.poses[:, :3, :3])
    positions = objects.poses[:, :3, 3]
    push = PushBatch(np.array([[0.3, 0.0, TABLE_Z + 0.02]]), np.array([0.1]))
    model = _model()
    predictions = [
        model.predict(pose_from_pos_quat(positions, sign * quats)[None], objects, push)
        for sign in (1.0, -1.0)
    ]
    np.testing.assert_array_equal(predictions[0], predictions[1])


def test_padding_does_not_change_the_predictions() -> None:
    objects = _tricky_scene()
    n = objects.num_objects
    rng = np.random.default_rng(3)
    pad = 3
    poses = np.concatenate([objects.poses, rng.normal(size=(pad, 4, 4))])[None]  # garbage
    sizes = np.concatenate([objects.sizes, np.full((pad, 3), 7.0)])[None]
    exponents = np.concatenate([np.stack([objects.e1, objects.e2], -1), np.ones((pad, 2))])[None]
    cls = shape_class_from_exponents(exponents[..., 0], exponents[..., 1])
    mask = np.r_[np.ones(n, bool), np.zeros(pad, bool)][None]
    args = ([[0.3, 0.0, TABLE_Z + 0.02]], [0.1], TABLE_Z)
    net, norm = _net(SQPDNet).eval(), Normalization.identity()
    padded, _ = encode_scene(poses, sizes, exponents, cls, *args, mask=mask)
    plain, _ = encode_scene(poses[:, :n], sizes[:, :n], exponents[:, :n], cls[:, :n], *args)
    with_padding = predict_scene_motion(net, norm, padded)
    np.testing.assert_allclose(with_padding[:, :n], predict_scene_motion(net, norm, plain),
                               atol=1e-7)
    assert np.isnan(with_padding[:, n:]).all()
    assert torch.all(padded.objects[:, :, n:] == 0) and torch.all(padded.objects[:, n:] == 0)


def test_permuting_the_other_objects_permutes_the_predictions() -> None:
    objects = _tricky_scene()
    order = np.array([3, 0, 6, 1, 5, 2, 4])
    permuted = ObjectSet(objects.poses[order], objects.sizes[order], objects.e1[order],
                         objects.e2[order], objects.table_z)
    push = PushBatch(np.array([[0.3, 0.0, TABLE_Z + 0.02], [0.6, 0.1, TABLE_Z + 0.05]]),
                     np.array([0.1, -2.5]))
    model = _model()
    predicted = model.predict(np.broadcast_to(objects.poses, (2, 7, 4, 4)), objects, push)
    predicted_permuted = model.predict(np.broadcast_to(permuted.poses, (2, 7, 4, 4)), permuted,
                                       push)
    np.testing.assert_allclose(predicted_permuted, predicted[:, order], atol=1e-6)  # float32


def test_predictions_keep_the_callers_body_frames() -> None:
    """Aligned frames never leak out: the returned poses stay paired with the given sizes."""
    objects = _tricky_scene()
    push = PushBatch(np.array([[0.3, 0.0, TABLE_Z + 0.02]]), np.array([0.1]))
    predicted = _model().predict(objects.poses[None], objects, push)[0]
    # For objects resting on a face (the aligned z is vertical) the planar motion only turns
    # them about world z: the height of the origin and of every original body axis is kept.
    # (Leaning objects move about their aligned, tilted z, as the labels were defined.)
    resting = [0, 1, 2, 4, 6]
    np.testing.assert_allclose(predicted[resting, 2], objects.poses[resting, 2], atol=1e-12)


def test_bfloat16_inference_stays_close_to_float32() -> None:
    objects = _tricky_scene()
    push = PushBatch(np.array([[0.3, 0.0, TABLE_Z + 0.02]]), np.array([0.1]))
    net = _net(SQPDNet)
    fp32, bf16 = (LearnedDynamics(net, Normalization.identity(),
                                  precision=p).predict(objects.poses[None], objects, push)
                  for p in ("float32", "bfloat16"))
    np.testing.assert_allclose(bf16[..., :3, 3], fp32[..., :3, 3], atol=2e-3)
    with pytest.raises(ValueError, match="precision"):
        LearnedDynamics(net, Normalization.identity(), precision="float16")


# --- checkpoints ---------------------------------------------------------------------------------


def test_checkpoint_round_trip_is_weights_only_and_exact(tmp_path: Path) -> None:
    model = _model(MLPDynamics, seed=4)
    rng = np.random.default_rng(4)
    norm = Normalization(*(torch.from_numpy(rng.uniform(0.5, 1.5, d).astype(np.float32))
                           for d in (FEATURE_DIM,) * 4 + (5, 5, 2, 2)))
    model = LearnedDynamics(model.net, norm)
    path = save_checkpoint(tmp_path / "model.pt", checkpoint_payload(
        model.net, norm, {"command": "test", "seed": 4}))
    raw = torch.load(path, weights_only=True)
    assert raw["model"] == "mlp" and raw["provenance"]["seed"] == 4
    loaded = load_model(path, precision="float32")  # the precision of ``model``
    objects = _tricky_scene()
    push = PushBatch(np.array([[0.3, 0.0, TABLE_Z + 0.02]]), np.array([0.1]))
    np.testing.assert_array_equal(loaded.predict(objects.poses[None], objects, push),
                                  model.predict(objects.poses[None], objects, push))
    backend = create_backend("mlp", checkpoint=path)
    assert backend.name == "mlp"
    with pytest.raises(ValueError, match="not 'sqpdnet'"):
        create_backend("sqpdnet", checkpoint=path)
    torch.save({"weights": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an sqpd dynamics checkpoint"):
        load_model(tmp_path / "other.pt")


# --- training, losses, metrics ------------------------------------------------------------------


def _synthetic_tuple(rng: np.random.Generator, sequence: int, n: int) -> PushTuple:
    """A scene of n objects and one push; objects ahead of the pusher slide and turn."""
    classes = rng.integers(0, 2, n).astype(np.uint8)
    sizes = np.where(classes[:, None] == ShapeClass.BOX, rng.uniform(0.015, 0.04, (n, 3)),
                     np.repeat(rng.uniform(0.015, 0.04, (n, 1)), 3, axis=1))
    lying = (classes == ShapeClass.BOX) & (rng.random(n) < 0.5)  # box resting on its side
    R = np.stack([rot_z(rng.uniform(-np.pi, np.pi)) @ (so3_exp([np.pi / 2, 0, 0]) if lie
                                                       else np.eye(3)) for lie in lying])
    height = np.where(lying, sizes[:, 1], sizes[:, 2])
    xy = np.column_stack([rng.uniform(0.3, 0.5, n), rng.uniform(-0.15, 0.15, n)])
    before = make_pose(R, np.column_stack([xy, TABLE_Z + height]))
    target = int(rng.integers(n))
    yaw = rng.uniform(-np.pi, np.pi)
    v = np.array([np.cos(yaw), np.sin(yaw)])
    start = xy[target] - 0.08 * v
    rel = xy - start
    along, lateral = rel @ v, rel @ np.array([-v[1], v[0]])
    contact = np.clip(1.0 - np.abs(lateral) / 0.05, 0.0, 1.0) * (along > 0)
    dxy = (0.04 * contact)[:, None] * v
    dtheta = -4.0 * lateral * contact
    after = before.copy()
    after[:, :3, :3] = rot_z(dtheta) @ before[:, :3, :3]
    after[:, :2, 3] += dxy
    return PushTuple(
        names=np.array([f"obj{i}" for i in range(n)]), shape_class=classes, sizes=sizes,
        e1=np.full(n, 0.2), e2=np.where(classes == ShapeClass.BOX, 0.2, 1.0),
        poses_before=before, poses_after=after,
        push_start=np.r_[start, TABLE_Z + 0.015], push_yaw=np.array(yaw),
        push_distance=np.array(0.1), table_z=np.array(TABLE_Z),
        cloud=np.zeros((0, 3), np.float32), cloud_labels=np.zeros(0, np.uint8),
        seed=np.array(0), sequence=np.array(sequence), step=np.array(0),
    )


@pytest.fixture(scope="module")
def splits(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("pushes")
    rng = np.random.default_rng(11)
    sizes = {"train": 48, "val": 24}
    for split, count in sizes.items():
        for seq in range(count):
            save_tuple(root / split, _synthetic_tuple(rng, seq, 1 + seq % 4))
    return {split: root / split for split in sizes}


def test_evaluate_model_of_the_static_model_is_the_mean_displacement(splits) -> None:
    tuples = list(iter_split(splits["val"]))
    metrics = evaluate_model(StaticModel(), tuples)
    shift = np.concatenate([np.linalg.norm(t.poses_after[:, :2, 3] - t.poses_before[:, :2, 3],
                                           axis=1) for t in tuples])
    turn = np.concatenate([wrap_angle(yaw_of(planar_frame(t.poses_after)[:, :3, :3])
                                      - yaw_of(planar_frame(t.poses_before)[:, :3, :3]))
                           for t in tuples])
    overall = metrics["overall"]
    assert overall["count"] == shift.size and metrics["num_tuples"] == len(tuples)
    assert overall["position_cm"]["mean"] == pytest.approx(100 * shift.mean(), rel=1e-12)
    assert overall["position_cm"]["std"] == pytest.approx(100 * shift.std(), rel=1e-12)
    assert overall["orientation_deg"]["mean"] == pytest.approx(np.degrees(np.abs(turn)).mean())
    assert sorted(metrics["by_num_objects"]) == ["1", "2", "3", "4"]
    assert metrics["by_num_objects"]["3"]["count"] == 3 * 6


def test_the_table_height_travels_with_the_scene() -> None:
    """Raising the table, the objects and the push by dz raises the prediction by dz and changes
    nothing else: heights are measured from the scene's own ``table_z``."""
    model, objects = _model(), _tricky_scene()
    push = PushBatch(np.array([[0.3, 0.0, TABLE_Z + 0.02]]), np.array([0.1]))
    dz = np.eye(4)
    dz[2, 3] = 0.31
    raised = ObjectSet(dz @ objects.poses, objects.sizes, objects.e1, objects.e2,
                       objects.table_z + 0.31)
    low = model.predict(objects.poses[None], objects, push)
    high = model.predict(raised.poses[None], raised,
                         PushBatch(push.start + [0.0, 0.0, 0.31], push.yaw))
    np.testing.assert_allclose(high, dz @ low, atol=1e-9)
    lowered_table = ObjectSet(objects.poses, objects.sizes, objects.e1, objects.e2, 0.0)
    assert not np.allclose(model.predict(objects.poses[None], lowered_table, push), low)


def test_dataset_labels_and_augmentation(splits) -> None:
    dataset = PushSampleDataset.from_dir(splits["val"], FeatureFrame.OBJECT)
    assert dataset.num_scenes == 24 and dataset.num_samples == sum(1 + s % 4 for s in range(24))
    # Labels are the rule's motion expressed in the aligned body frame: |dxy| is frame-free.
    tuples = list(iter_split(splits["val"]))
    shift = np.concatenate([np.linalg.norm(t.poses_after[:, :2, 3] - t.poses_before[:, :2, 3],
                                           axis=1) for t in tuples])
    _, target, _ = dataset.all_samples()
    np.testing.assert_allclose(target[:, :2].norm(dim=1).numpy(), shift, atol=1e-6)

    features = dataset.features
    noisy = augment(features, 0.02, torch.Generator().manual_seed(0))
    pair = features.mask[:, :, None] & features.mask[:, None, :]  # (S, N, N) real columns
    own = torch.eye(pair.shape[1], dtype=torch.bool)[None] & pair
    others = ~torch.eye(pair.shape[1], dtype=torch.bool)[None] & pair
    before, after = features.objects, noisy.objects
    assert torch.equal(after[..., VALID], before[..., VALID])
    assert torch.equal(after[own][:, POSE], before[own][:, POSE])  # the ego's own pose: exact
    assert not torch.equal(after[others][:, POSE], before[others][:, POSE])
    assert not torch.equal(after[own][:, SHAPE], before[own][:, SHAPE])  # shapes: all perturbed
    ratio = after[pair][:, SHAPE] / before[pair][:, SHAPE]
    assert 0.005 < (ratio - 1).std() < 0.04
    assert torch.all(after[~pair] == 0)  # padding stays zero
    exponents = after[pair][:, EXPONENTS]
    assert exponents.min() >= 0.2 and exponents.max() <= 1.7
    assert torch.equal(noisy.action, features.action)


def test_loss_forms() -> None:
    position = torch.tensor([[0.01, 0.0]])
    direction = torch.tensor([[np.cos(0.5), np.sin(0.5)]], dtype=torch.float32)
    target = torch.tensor([[0.0, 0.02, 0.0]])
    for form, expected in (("cosine", 1 - np.cos(0.5)), ("squared_cosine", (1 - np.cos(0.5)) ** 2)):
        total, pos, ori = push_loss(position, direction, target, orientation_weight=0.1,
                                    orientation_loss=form)
        assert pos.item() == pytest.approx(5e-4, rel=1e-5)
        assert ori.item() == pytest.approx(expected, rel=1e-5)
        assert total.item() == pytest.approx(5e-4 + 0.1 * expected, rel=1e-5)


@pytest.mark.parametrize(("field", "value"), [
    ("model", "cnn"), ("epochs", 0), ("batch_size", 0), ("lr", -1.0), ("noise_std", -0.1),
    ("orientation_loss", "l1"), ("grad_clip_norm", 0.0), ("device", "nonsense"),
])
def test_train_config_rejects_bad_values(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        TrainConfig(**{field: value})


def test_cosine_schedule_rates() -> None:
    config = TrainConfig(epochs=10, lr=1e-3, lr_schedule="cosine")
    assert config.learning_rate(0) == pytest.approx(1e-3)
    assert config.learning_rate(5) == pytest.approx(5e-4)
    assert config.learning_rate(9) == pytest.approx(1e-3 * (1 + np.cos(0.9 * np.pi)) / 2)
    assert TrainConfig(epochs=10, lr=1e-3, lr_schedule="constant").learning_rate(9) == 1e-3
    with pytest.raises(ValueError, match="lr_schedule"):
        TrainConfig(lr_schedule="step")


def test_training_reduces_the_loss_and_resumes_exactly(splits, tmp_path: Path) -> None:
    # The loop itself, with the paper's loss at a constant rate (the settings these thresholds
    # were set with; the default cosine schedule has almost no rate left in the last of 3 epochs).
    config = TrainConfig(model="sqpdnet", epochs=3, batch_size=8, seed=3, num_threads=1,
                         lr_schedule="constant", orientation_loss="cosine")
    straight = train(config, splits["train"], splits["val"], tmp_path / "straight",
                     progress=False, command="pytest")
    history = straight["history"]
    assert [h["epoch"] for h in history] == [1, 2, 3]
    assert history[-1]["train_loss"] < 0.5 * history[0]["train_loss"]
    assert history[-1]["val_loss"] < history[0]["val_loss"]
    run = tmp_path / "straight"
    for name in (BEST_CHECKPOINT, LAST_CHECKPOINT, "train_log.json", "loss_curve.png"):
        assert (run / name).is_file()
    log = json.loads((run / "train_log.json").read_text())
    assert log["provenance"]["command"] == "pytest" and log["wall_time_s"] > 0

    short = TrainConfig(model="sqpdnet", epochs=2, batch_size=8, seed=3, num_threads=1,
                        lr_schedule="constant", orientation_loss="cosine")
    train(short, splits["train"], splits["val"], tmp_path / "resumed", progress=False)
    resumed = train(config, splits["train"], splits["val"], tmp_path / "resumed", progress=False)
    for a, b in zip(resumed["history"], history, strict=True):
        assert a["val_loss"] == pytest.approx(b["val_loss"], rel=1e-5)
    with pytest.raises(ValueError, match="lr"):
        train(TrainConfig(epochs=5, lr=1e-3, seed=3, lr_schedule="constant",
                          orientation_loss="cosine"), splits["train"], splits["val"],
              tmp_path / "resumed", progress=False)

    model = load_model(run / BEST_CHECKPOINT, expected_kind="sqpdnet")
    metrics = evaluate_model(model, list(iter_split(splits["val"])))
    static = evaluate_model(StaticModel(), list(iter_split(splits["val"])))
    assert metrics["overall"]["count"] == static["overall"]["count"]


def test_fine_tuning_starts_from_the_init_checkpoint(splits, tmp_path: Path) -> None:
    """--init: the first epoch starts from the shipped weights and keeps their normalisation
    (its validation loss is the shipped model's, far below a fresh network's); a checkpoint of
    another model is refused."""
    shipped = shipped_checkpoint("sqpdnet")
    base = {"model": "sqpdnet", "epochs": 1, "batch_size": 8, "seed": 3, "num_threads": 1,
            "lr_schedule": "constant"}
    tiny = TrainConfig(**base, lr=1e-9, init_checkpoint=str(shipped))
    tuned = train(tiny, splits["train"], splits["val"], tmp_path / "tuned", progress=False)
    fresh = train(TrainConfig(**base, lr=1e-9), splits["train"], splits["val"],
                  tmp_path / "fresh", progress=False)
    saved = torch.load(tmp_path / "tuned" / BEST_CHECKPOINT, weights_only=True)
    reference = torch.load(shipped, weights_only=True)
    assert saved["normalization"].keys() == reference["normalization"].keys()
    for key, value in reference["normalization"].items():
        assert torch.equal(torch.as_tensor(saved["normalization"][key]), torch.as_tensor(value))
    for key, value in reference["state_dict"].items():
        assert torch.allclose(saved["state_dict"][key], value, atol=1e-6), key
    assert tuned["history"][0]["val_loss"] != fresh["history"][0]["val_loss"]
    with pytest.raises(ValueError, match="holds a 'sqpdnet' model"):
        train(TrainConfig(**{**base, "model": "mlp"}, init_checkpoint=str(shipped)),
              splits["train"], splits["val"], tmp_path / "wrong", progress=False)


def test_finetune_study_curve_and_its_base(splits, tmp_path: Path) -> None:
    """The study's structure; fine-tuning at a vanishing rate leaves the shipped model as it is,
    so its scores equal the unadapted model's, while a fresh network's differ."""
    config = FinetuneConfig(pushes=(10, 30), val_fraction=0.2, finetune_epochs=1,
                            finetune_lr=1e-12, scratch_epochs=1, baselines=("static",))
    result = run_study(splits["train"], splits["val"], tmp_path / "study", config,
                       progress=False)
    assert result["pushes"] == [10, 30] and result["num_test_tuples"] == 24
    assert result["recorded_pushes"] == [10, 30]  # tuples 000000_00.. : one per push
    assert result["num_val_tuples"] == round(0.2 * 48)
    for kind in ("finetuned", "scratch"):
        assert len(result[kind]["pos_err_cm"]) == len(result[kind]["rot_sym_err_deg"]) == 2
        assert all(Path(c).is_file() for c in result[kind]["checkpoints"])
    assert result["finetuned"]["pos_err_cm"] == pytest.approx(
        [result["base"]["pos_err_cm"]] * 2, rel=1e-4)
    assert result["scratch"]["pos_err_cm"][0] != pytest.approx(result["base"]["pos_err_cm"])
    assert set(result) >= {"base", "static", "config"}
    with pytest.raises(ValueError, match="fewer than 100"):
        run_study(splits["train"], splits["val"], tmp_path / "big",
                  FinetuneConfig(pushes=(100,), baselines=()), progress=False)
