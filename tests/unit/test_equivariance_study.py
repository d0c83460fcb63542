"""The SE(2) equivariance check and the single-tuple equivariance study (appendix D.2).

Synthetic push tuples (built in memory) follow a simple analytic rule: the pushed object slides
along the push and turns with its lateral offset from the push line. They test the mechanics
(transforms, training on one tuple, metrics), not what a model learns from physics.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from sqpd_core.commands import register_eval
from sqpd_core.data.dataset import PushTuple, save_tuple
from sqpd_core.data.objects import ShapeClass
from sqpd_core.dynamics.equivariance import (
    equivariance_study,
    numerical_equivariance,
    random_planar_transforms,
    transform_tuple,
)
from sqpd_core.dynamics.interface import ObjectSet, PushBatch
from sqpd_core.dynamics.plots import plot_equivariance_study
from sqpd_core.dynamics.sqpdnet import MLPDynamics, SQPDNet
from sqpd_core.geometry import make_pose, rot_z, so3_exp, wrap_angle

TABLE_Z = 0.243  # non-zero, to catch heights measured from the world origin
STEPS = 100  # Adam steps per fit: train errors well below 1 mm


def _pushed_object(rng: np.random.Generator, sequence: int, n: int = 1) -> PushTuple:
    """n objects, the first pushed: it slides 3-6 cm along the push and turns by its offset."""
    classes = rng.integers(0, 2, n).astype(np.uint8)
    sizes = np.where(classes[:, None] == ShapeClass.BOX, rng.uniform(0.015, 0.04, (n, 3)),
                     np.repeat(rng.uniform(0.015, 0.04, (n, 1)), 3, axis=1))
    lying = (classes == ShapeClass.BOX) & (rng.random(n) < 0.5)  # a box on its side
    R = np.stack([rot_z(rng.uniform(-np.pi, np.pi)) @ (so3_exp([np.pi / 2, 0, 0]) if lie
                                                       else np.eye(3)) for lie in lying])
    height = np.where(lying, sizes[:, 1], sizes[:, 2])
    xy = np.column_stack([rng.uniform(0.3, 0.5, n), rng.uniform(-0.15, 0.15, n)])
    yaw = rng.uniform(-np.pi, np.pi)
    v, normal = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    offset = rng.uniform(-0.01, 0.01)
    start = xy[0] - 0.08 * v + offset * normal
    before = make_pose(R, np.column_stack([xy, TABLE_Z + height]))
    after = before.copy()
    after[0, :3, :3] = rot_z(-4.0 * offset) @ before[0, :3, :3]
    after[0, :2, 3] += rng.uniform(0.03, 0.06) * v
    return PushTuple(
        names=np.array([f"obj{sequence}_{i}" for i in range(n)]), shape_class=classes,
        sizes=sizes, e1=np.full(n, 0.2), e2=np.where(classes == ShapeClass.BOX, 0.2, 1.0),
        poses_before=before, poses_after=after,
        push_start=np.r_[start, TABLE_Z + 0.015], push_yaw=np.array(yaw),
        push_distance=np.array(0.1), table_z=np.array(TABLE_Z),
        cloud=np.zeros((0, 3), np.float32), cloud_labels=np.zeros(0, np.uint8),
        seed=np.array(0), sequence=np.array(sequence), step=np.array(0),
    )


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    """One torch thread: the tiny full-batch fits are slower with more on a loaded CPU."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="module")
def pool() -> list[PushTuple]:
    """Three single-object tuples, a two-object one and an unmoved one (both skipped)."""
    rng = np.random.default_rng(5)
    tuples = [_pushed_object(rng, seq) for seq in range(3)]
    still = _pushed_object(rng, 3)
    still = replace(still, poses_after=still.poses_before.copy())
    return [*tuples, _pushed_object(rng, 4, n=2), still]


def test_transform_tuple_moves_scene_and_push_alike(pool: list[PushTuple]) -> None:
    item = pool[0]
    C, theta = random_planar_transforms(1, np.random.default_rng(0))
    moved = transform_tuple(item, C[0], float(theta[0]))
    np.testing.assert_allclose(moved.poses_before, C[0] @ item.poses_before, atol=0)
    np.testing.assert_allclose(moved.poses_after, C[0] @ item.poses_after, atol=0)
    start = moved.push_start - C[0, :3, 3]
    np.testing.assert_allclose(C[0, :3, :3].T @ start, item.push_start, atol=1e-12)
    assert float(wrap_angle(moved.push_yaw - item.push_yaw - theta[0])) == pytest.approx(0.0)
    assert moved.push_start[2] == item.push_start[2]  # planar: heights are kept


def test_numerical_check_separates_sqpdnet_from_the_mlp(pool: list[PushTuple]) -> None:
    scenes = pool[:4]  # one and two objects
    results = {}
    for cls in (SQPDNet, MLPDynamics):
        with torch.random.fork_rng():
            torch.manual_seed(0)
            net = cls()
        results[cls.kind] = numerical_equivariance(net, scenes, 1000,
                                                   rng=np.random.default_rng(1))
    sqpdnet, mlp = results["sqpdnet"], results["mlp"]
    assert sqpdnet["num_predictions"] == 1000 * 5 and sqpdnet["max_base_motion_m"] > 1e-3
    assert sqpdnet["max_position_dev_m"] <= 1e-5
    assert sqpdnet["max_yaw_dev_rad"] <= 1e-4
    assert sqpdnet["max_rotation_dev_rad"] <= 1e-4
    assert mlp["max_position_dev_m"] > 1e-2  # >> SQPD-Net's 1e-5 m
    assert mlp["max_yaw_dev_rad"] > 1e-3


class _TurnsTransformedScenes:
    """Not equivariant by a known amount: keeps the first scene (the untransformed one in
    numerical_equivariance) and turns every object of the others by TURN about base z."""

    name = "turns transformed scenes"
    TURN = 0.1  # rad

    def predict(self, poses: np.ndarray, objects: ObjectSet, push: PushBatch) -> np.ndarray:
        del objects, push
        out = poses.copy()
        out[1:, :, :3, :3] = rot_z(self.TURN) @ poses[1:, :, :3, :3]
        return out


def test_numerical_check_measures_a_known_deviation_across_plus_minus_pi(
    pool: list[PushTuple],
) -> None:
    """Every transformed prediction is off by exactly 0.1 rad of yaw, also where it crosses
    ±pi (1000 random headings: ~16 of them land within 0.1 rad below pi), and by nothing else."""
    result = numerical_equivariance(_TurnsTransformedScenes(), pool[:1], 1000,
                                    rng=np.random.default_rng(2))
    assert result["max_yaw_dev_rad"] == pytest.approx(0.1, abs=1e-9)
    assert result["max_rotation_dev_rad"] == pytest.approx(0.1, abs=1e-9)
    assert result["max_position_dev_m"] == pytest.approx(0.0, abs=1e-12)
    assert result["max_base_motion_m"] == 0.0


def test_study_sqpdnet_generalises_to_transformed_copies_and_the_mlp_does_not(
    pool: list[PushTuple], tmp_path: Path
) -> None:
    study = equivariance_study(pool, repeats=2, copies=3, steps=STEPS, seed=0,
                               rng=np.random.default_rng(2))
    sqpdnet, mlp = study["sqpdnet"], study["mlp"]
    for summary in (sqpdnet, mlp):
        assert summary["num_evaluations"] == 6
        rows = summary["per_repeat"]
        assert len({row["tuple"] for row in rows}) == 2  # a different tuple each repeat
        assert all(row["gt_displacement_cm"] >= 1.0 for row in rows)  # unmoved one skipped
        assert summary["train_position_cm"]["mean"] < 0.1  # < 1 mm
    assert [r["tuple"] for r in sqpdnet["per_repeat"]] == [r["tuple"] for r in mlp["per_repeat"]]
    assert sqpdnet["test_train_ratio"] == pytest.approx(1.0, abs=0.01)
    assert sqpdnet["test_orientation_deg"]["mean"] == pytest.approx(
        sqpdnet["train_orientation_deg"]["mean"], rel=0.01, abs=1e-4)
    assert mlp["test_train_ratio"] > 100.0 * sqpdnet["test_train_ratio"]
    assert mlp["test_position_cm"]["mean"] > 0.5  # > 5 mm off on the moved copies
    again = equivariance_study(pool, models=("sqpdnet",), repeats=2, copies=3, steps=STEPS,
                               seed=0, rng=np.random.default_rng(2))
    assert again["sqpdnet"]["per_repeat"] == sqpdnet["per_repeat"]  # seeded: reproducible
    plot = plot_equivariance_study(study, tmp_path / "plots" / "study.png", title="test")
    assert plot.stat().st_size > 1000
    with pytest.raises(ValueError, match="4 repeats .* the pool has 3"):
        equivariance_study(pool, repeats=4, copies=1, steps=1)


def test_eval_equivariance_command(pool: list[PushTuple], tmp_path: Path) -> None:
    data = tmp_path / "split"
    for item in pool:
        save_tuple(data, item)
    parser = argparse.ArgumentParser()
    register_eval(parser.add_subparsers())
    out = tmp_path / "out" / "equivariance.json"
    args = parser.parse_args([
        "eval", "equivariance", "--data", str(data), "--json", str(out), "--repeats", "2",
        "--copies", "2", "--transforms", "50", "--scenes", "3", "--steps", "5",
        "--plot", str(tmp_path / "out" / "equivariance.png"),
    ])
    assert args.func(args) == 0
    report = json.loads(out.read_text())
    assert report["numerical"]["num_transforms"] == 50
    assert report["numerical"]["max_position_dev_m"] <= 1e-5
    assert set(report["study"]) == {"sqpdnet", "mlp"}
    assert (tmp_path / "out" / "equivariance.png").is_file()
    record = report["provenance"]
    assert record["seed"] == 0 and record["data"] == {"split": str(data.resolve())}
    assert list(record["checkpoints"]) == ["sqpdnet"]  # the shipped one, for the numerical check
    assert len(record["checkpoints"]["sqpdnet"]["sha256"]) == 64
