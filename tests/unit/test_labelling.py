"""Labelling pushes without ground truth (sqpd_core.data.labelling): synthetic views of known
poses, every reason for no label, and real simulated pushes scored against the simulator."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import pytest

from sqpd_core.data.labelling import (
    LabelConfig,
    carried_reference,
    label_errors,
    label_push,
    summarise_label_errors,
)
from sqpd_core.data.objects import BOX_EXPONENTS, CYLINDER_EXPONENTS, ShapeClass
from sqpd_core.geometry import make_pose, rot_z, so3_exp
from sqpd_core.perception.fitting import FittedSuperquadric
from sqpd_core.superquadrics.sampling import sample_surface_normals

if TYPE_CHECKING:
    from sim_bridge.cell.world import SimWorld
    from sqpd_core.perception.paths import PerceptionPath

TABLE_Z = 0.243  # [m]
CAMERA = np.array([0.06, 0.0, 0.962])  # wrist camera at the capture pose, base frame [m]
BOX_SIZES = np.array([0.03, 0.05, 0.04])  # [m], three different half-extents
CYLINDER_SIZES = np.array([0.03, 0.03, 0.05])  # [m]


def upright(x: float, y: float, yaw: float, sizes: np.ndarray) -> np.ndarray:
    """(4, 4) pose resting on the table."""
    return make_pose(rot_z(yaw), [x, y, TABLE_Z + sizes[2]])


def fit(pose: np.ndarray, sizes: np.ndarray, shape: ShapeClass) -> FittedSuperquadric:
    e1, e2 = BOX_EXPONENTS if shape is ShapeClass.BOX else CYLINDER_EXPONENTS
    return FittedSuperquadric(pose=pose, sizes=np.asarray(sizes, dtype=np.float64), e1=e1,
                              e2=e2, shape_class=shape, fit_error=0.001)


def view(obj: FittedSuperquadric, pose: np.ndarray, rng: np.random.Generator,
         noise: float = 0.001, count: int = 3000) -> np.ndarray:
    """(K, 3) points of ``obj`` at ``pose`` that face the camera and lie above the table, with
    Gaussian noise of ``noise`` [m]."""
    points, normals = sample_surface_normals(obj.sizes, obj.e1, obj.e2, count, rng, pose=pose)
    facing = np.einsum("ij,ij->i", normals, CAMERA - points) > 0
    seen = points[facing & (points[:, 2] > TABLE_Z + 0.003)]
    return seen + rng.normal(0.0, noise, seen.shape)


def errors_of(label: np.ndarray | None, truth: np.ndarray, obj: FittedSuperquadric
              ) -> tuple[float, float]:
    e = label_errors([label], truth[None], obj.sizes[None], np.array([obj.e1]),
                     np.array([obj.e2]))
    return float(e["position_cm"][0]), float(e["orientation_deg"][0])


@pytest.mark.parametrize("shape, sizes", [(ShapeClass.BOX, BOX_SIZES),
                                          (ShapeClass.CYLINDER, CYLINDER_SIZES)])
def test_a_one_sided_view_is_labelled_back_to_its_pose(shape: ShapeClass,
                                                       sizes: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    before = fit(upright(0.40, 0.02, 0.3, sizes), sizes, shape)
    truth = upright(0.46, -0.01, 0.3 + math.radians(25), sizes)  # 6.7 cm, turned 25 deg
    points = view(before, truth, rng)
    # Recognition after the push: 1 cm and 8 deg off, axes in the other order (yaw + 90 deg);
    # the label must do better than this initial guess.
    permuted = sizes[[1, 0, 2]]
    after = fit(upright(0.468, -0.016, 0.3 + math.radians(25 + 90 + 8), permuted), permuted,
                shape)
    label = label_push([before], points, np.ones(len(points), np.uint32), [after], TABLE_Z,
                       LabelConfig(), rng)
    assert label.complete, label.objects[0].reason
    result = label.objects[0]
    assert result.fitness > 0.95 and result.rmse < 0.003 and result.segment == 1
    position_cm, orientation_deg = errors_of(result.pose_after, truth, before)
    assert position_cm < 0.3
    assert orientation_deg < 2.0
    assert np.allclose(result.pose_after[:3, 2], [0, 0, 1])  # upright ...
    assert result.pose_after[2, 3] == pytest.approx(TABLE_Z + sizes[2])  # ... on the table
    if shape is ShapeClass.CYLINDER:  # spin is not observable: the before yaw is kept
        assert np.allclose(result.pose_after[:3, :3], before.pose[:3, :3])
    else:  # the label is in the before object's axes, not the after recognition's
        assert _angle(result.pose_after[:3, :3], truth[:3, :3]) < 2.0


def _angle(r_a: np.ndarray, r_b: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip((np.trace(r_a.T @ r_b) - 1) / 2, -1, 1)))


def test_two_objects_are_associated_by_position_and_shape() -> None:
    rng = np.random.default_rng(1)
    box = fit(upright(0.40, 0.08, 0.0, BOX_SIZES), BOX_SIZES, ShapeClass.BOX)
    cylinder = fit(upright(0.40, -0.06, 0.0, CYLINDER_SIZES), CYLINDER_SIZES,
                   ShapeClass.CYLINDER)
    box_after = upright(0.45, 0.06, 0.2, BOX_SIZES)
    cylinder_after = upright(0.42, -0.07, 0.0, CYLINDER_SIZES)
    cloud_box, cloud_cylinder = view(box, box_after, rng), view(cylinder, cylinder_after, rng)
    points = np.concatenate([cloud_cylinder, cloud_box])
    labels = np.repeat(np.array([1, 2], np.uint32), [len(cloud_cylinder), len(cloud_box)])
    fits = [fit(cylinder_after, CYLINDER_SIZES, ShapeClass.CYLINDER),
            fit(box_after, BOX_SIZES, ShapeClass.BOX)]  # in label order, unlike the before list
    label = label_push([box, cylinder], points, labels, fits, TABLE_Z, LabelConfig(), rng)
    assert label.complete
    assert [o.segment for o in label.objects] == [2, 1]
    assert errors_of(label.poses_after[0], box_after, box)[0] < 0.3
    assert errors_of(label.poses_after[1], cylinder_after, cylinder)[0] < 0.3


def _single(before: FittedSuperquadric, points: np.ndarray, labels: np.ndarray,
            fits: list[FittedSuperquadric], config: LabelConfig | None = None) -> str:
    result = label_push([before], points, labels, fits, TABLE_Z, config or LabelConfig(),
                        np.random.default_rng(2))
    assert not result.complete and result.poses_after == [None]
    return result.objects[0].reason


def test_every_reason_for_no_label() -> None:
    rng = np.random.default_rng(3)
    box = fit(upright(0.40, 0.0, 0.0, BOX_SIZES), BOX_SIZES, ShapeClass.BOX)
    moved = upright(0.45, 0.0, 0.1, BOX_SIZES)
    points = view(box, moved, rng)
    ones = np.ones(len(points), np.uint32)
    after = fit(moved, BOX_SIZES, ShapeClass.BOX)

    empty = np.zeros((0, 3))
    assert _single(box, empty, np.zeros(0, np.uint32), []).startswith("unmatched")
    far = fit(upright(0.70, 0.0, 0.1, BOX_SIZES), BOX_SIZES, ShapeClass.BOX)
    assert _single(box, points, ones, [far]).startswith("unmatched")  # moved 30 cm
    other_shape = fit(moved, BOX_SIZES * [3.0, 1.0, 1.0], ShapeClass.BOX)
    assert _single(box, points, ones, [other_shape]).startswith("unmatched")
    assert _single(box, points[:10], ones[:10], [after]).startswith("too few points")

    blob = moved[:3, 3] + rng.normal(0.0, 0.03, (300, 3))  # not this box's surface
    assert _single(box, blob, np.ones(300, np.uint32), [after]).startswith("low fitness")

    # Leaning 35 deg (ICP finds the tilt), and fallen on its side: the recognised height
    # changed (0.05 m half-height instead of 0.04 m).
    leaning = moved @ make_pose(so3_exp([math.radians(35), 0.0, 0.0]), [0.0, 0.0, 0.0])
    cloud = view(box, leaning, rng)
    assert _single(box, cloud, np.ones(len(cloud), np.uint32),
                   [after]).startswith("toppled: tilt")
    lying_sizes = BOX_SIZES[[0, 2, 1]]
    lying = fit(upright(0.45, 0.0, 0.1, lying_sizes), lying_sizes, ShapeClass.BOX)
    cloud = view(lying, lying.pose, rng)
    assert _single(box, cloud, np.ones(len(cloud), np.uint32),
                   [lying]).startswith("toppled: recognised half-height")

    # Another segment's points inside the labelled box (a neighbour it cannot be).
    centre = (moved @ [-0.015, 0.0, 0.0, 1.0])[:3]  # 1.5 cm deep inside the box
    inside = centre + rng.uniform(-0.003, 0.003, (40, 3))
    both = np.concatenate([points, inside])
    labels = np.concatenate([ones, np.full(40, 2, np.uint32)])
    neighbour = fit(make_pose(np.eye(3), centre), np.full(3, 0.005), ShapeClass.BOX)
    assert _single(box, both, labels, [after, neighbour]).startswith("overlap")

    # Two like objects and one fit halfway between them: which one moved there is unknown.
    twin = fit(upright(0.40, 0.12, 0.0, BOX_SIZES), BOX_SIZES, ShapeClass.BOX)
    between = upright(0.40, 0.06, 0.0, BOX_SIZES)
    cloud = view(box, between, rng)
    result = label_push([box, twin], cloud, np.ones(len(cloud), np.uint32),
                        [fit(between, BOX_SIZES, ShapeClass.BOX)], TABLE_Z, LabelConfig(), rng)
    assert [o.reason.split(":")[0] for o in result.objects] == ["ambiguous", "unmatched"]
    assert not result.complete


def test_config_is_validated() -> None:
    for field, value in (("max_association_distance", 0.0), ("correspondence_distance", -1.0),
                         ("min_fitness", 1.5), ("max_tilt", 2.0), ("iterations", 0),
                         ("ambiguity_margin", math.nan), ("max_intrusions", -1)):
        with pytest.raises(ValueError, match=field):
            replace(LabelConfig(), **{field: value})


def test_errors_and_their_summary() -> None:
    sizes = np.stack([BOX_SIZES, CYLINDER_SIZES, BOX_SIZES])
    e1 = np.array([0.2, 0.2, 0.2])
    e2 = np.array([0.2, 1.0, 0.2])
    truth = np.stack([upright(0.4, 0.0, 0.0, BOX_SIZES), upright(0.5, 0.0, 0.0, CYLINDER_SIZES),
                      upright(0.3, 0.0, 0.0, BOX_SIZES)])
    labels = [upright(0.41, 0.0, math.pi, BOX_SIZES),  # 1 cm off, turned by a symmetry
              upright(0.5, 0.0, 1.0, CYLINDER_SIZES),  # spun: the same cylinder
              None]
    errors = label_errors(labels, truth, sizes, e1, e2)
    assert errors["labelled"].tolist() == [True, True, False]
    assert np.allclose(errors["position_cm"][:2], [1.0, 0.0])
    assert np.allclose(errors["orientation_deg"][:2], [0.0, 0.0], atol=1e-4)
    assert np.isnan(errors["position_cm"][2])
    turned = label_errors([upright(0.4, 0.0, math.radians(10), BOX_SIZES)], truth[:1],
                          sizes[:1], e1[:1], e2[:1])
    assert turned["orientation_deg"][0] == pytest.approx(10.0)
    summary = summarise_label_errors([errors, turned])
    assert summary["count_labelled"] == 3 and summary["count_total"] == 4
    assert summary["position_cm"]["median"] == pytest.approx(0.0)
    assert summary["orientation_deg"]["mean"] == pytest.approx(10.0 / 3, abs=1e-4)
    assert summarise_label_errors([])["position_cm"]["median"] is None
    moved = carried_reference(truth[:1], upright(0.45, 0.0, 0.5, BOX_SIZES)[None],
                              upright(0.41, 0.0, 0.0, BOX_SIZES)[None])
    assert np.allclose(moved[0][:2, 3], [0.45 + 0.01 * math.cos(0.5), 0.01 * math.sin(0.5)])


SIM_SEEDS = range(6)  # 2 or 3 known objects each


def _perceive(world: SimWorld, path: PerceptionPath, viewpoint: np.ndarray,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray,
                                                 list[FittedSuperquadric]]:
    """Capture at the capture pose, preprocess, segment and recognise: (2048, 3) float32
    base-frame points [m], (2048,) labels, the fits."""
    from sqpd_core.perception.pipeline import PipelineConfig, preprocess_scene

    geometry = world.config.geometry
    frame = world.render_camera(world.wrist_camera_pose(), rng)
    points = preprocess_scene(frame.points, frame.camera_pose, PipelineConfig(geometry=geometry),
                              rng).points
    labels = path.segment(points, viewpoint)
    return points, labels, path.recognize(points, labels, geometry.table_z, rng)


def _simulated_pushes() -> list[dict[str, np.ndarray]]:
    """Per seeded scene with a successful push: label errors of the labels and of the
    no-motion labels (the before poses), and which objects moved more than 1 cm."""
    from sim_bridge.cell.config import CameraConfig, CellConfig
    from sim_bridge.cell.world import SimWorld
    from sim_bridge.datagen.generate import GENERATION_PUSH
    from sim_bridge.push import execute_push
    from sqpd_core.perception.evaluation import TrueObject, match_fits
    from sqpd_core.perception.paths import capture_viewpoint, perception_path
    from sqpd_core.planning.push_sampler import PushSamplerConfig, push_candidates, sample_push

    cell, camera = CellConfig(), CameraConfig()
    table_z = cell.geometry.table_z
    sampler = PushSamplerConfig(push_distance=GENERATION_PUSH.distance)
    path, viewpoint = perception_path("geometric", table_z=table_z), capture_viewpoint()
    out = []
    for seed in SIM_SEEDS:
        rng = np.random.default_rng(seed)
        with SimWorld(cell, camera) as world:
            assert world.random_drop("known", 2 + seed % 2, rng)
            _, _, before_fits = _perceive(world, path, viewpoint, rng)
            before = world.object_poses()
            specs = world.object_specs
            candidates = push_candidates(before, np.stack([s.half_extents for s in specs]),
                                         np.array([int(s.shape) for s in specs], np.uint8),
                                         table_z, sampler)
            pushed = False
            for _ in range(10):
                index = sample_push(candidates, rng)
                if index < 0:
                    break
                state = world.save_state()
                pushed = execute_push(world, candidates.start[index], candidates.yaw[index],
                                      sampler.push_distance, GENERATION_PUSH,
                                      cell.capture_joints).success
                if not pushed:
                    world.restore_state(state)
                world.remove_state(state)
                if pushed:
                    break
            if not pushed:
                continue
            after = world.object_poses()
            points, labels, after_fits = _perceive(world, path, viewpoint, rng)
        truth = [TrueObject(s.shape, before[i], s.half_extents, *s.exponents)
                 for i, s in enumerate(specs)]
        pairs = match_fits(before_fits, truth, 0.05)  # the recognised objects and their truth
        objects = [before_fits[f] for f, _ in pairs]
        true_index = [t for _, t in pairs]
        result = label_push(objects, points, labels, after_fits, table_z, LabelConfig(), rng)
        reference = carried_reference(before[true_index], after[true_index],
                                      np.stack([o.pose for o in objects]))
        shapes = (np.stack([o.sizes for o in objects]), np.array([o.e1 for o in objects]),
                  np.array([o.e2 for o in objects]))
        moved = np.linalg.norm(after[true_index, :2, 3] - before[true_index, :2, 3], axis=1)
        out.append({"labels": label_errors(result.poses_after, reference, *shapes),
                    "still": label_errors([o.pose for o in objects], reference, *shapes),
                    "moved": moved > 0.01, "objects": np.array(len(specs))})
    return out


@pytest.mark.sim
def test_simulated_pushes_are_labelled_close_to_the_truth() -> None:
    pushes = _simulated_pushes()
    assert len(pushes) >= 5
    summary = summarise_label_errors([p["labels"] for p in pushes])
    moved = np.concatenate([p["moved"] for p in pushes])

    def moved_only(key: str) -> dict[str, object]:
        return summarise_label_errors([{
            name: np.concatenate([p[key][name] for p in pushes])[moved]
            for name in ("labelled", "position_cm", "orientation_deg")}])

    labels_moved, still_moved = moved_only("labels"), moved_only("still")
    print(f"\nlabels, {len(pushes)} pushes: {summary}\nmoved objects, labels: {labels_moved}"
          f"\nmoved objects, no-motion labels: {still_moved}")
    objects = int(sum(int(p["objects"]) for p in pushes))
    assert summary["count_labelled"] >= 0.75 * objects
    assert summary["position_cm"]["median"] < 0.5
    assert summary["orientation_deg"]["median"] < 2.0
    assert summary["position_cm"]["p90"] < 1.5
    assert labels_moved["count_labelled"] >= 3
    # The pushed objects: the labels follow them, the before poses do not.
    assert still_moved["position_cm"]["median"] > 3.0
    assert labels_moved["position_cm"]["median"] < 0.2 * still_moved["position_cm"]["median"]
