"""The push action sampler of appendix D.1 (sqpd_core.planning.push_sampler)."""

from __future__ import annotations

import numpy as np
import pytest

from sqpd_core.data.objects import ShapeClass
from sqpd_core.geometry import make_pose, quat_to_matrix, se2_pose
from sqpd_core.planning.push_sampler import (
    PushSamplerConfig,
    footprint_support,
    paired_support,
    push_candidates,
    sample_push,
)

CONFIG = PushSamplerConfig()


def _random_scene(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = rng.normal(size=(n, 4))
    poses = make_pose(quat_to_matrix(q), rng.uniform(-0.2, 0.2, (n, 3)))
    sizes, shapes = rng.uniform(0.01, 0.1, (n, 3)), rng.integers(0, 2, n)
    sizes[:, 1] = np.where(shapes == ShapeClass.CYLINDER, sizes[:, 0], sizes[:, 1])  # round
    return poses, sizes, shapes


def test_a_tall_object_gets_all_160_candidates_and_a_flat_one_fewer() -> None:
    poses = np.stack([se2_pose(0.4, 0.0, 0.3), se2_pose(0.6, 0.1, 0.0)])
    poses[:, 2, 3] = [0.11, 0.01]  # table at 0: a 22 cm tall box and a 2 cm flat one
    sizes = np.array([[0.03, 0.04, 0.11], [0.05, 0.05, 0.01]])
    cands = push_candidates(poses, sizes, np.zeros(2, dtype=int), 0.0, CONFIG)
    counts = np.bincount(cands.object_index, minlength=2)
    assert counts[0] == 160  # 8 directions x 5 heights x 4 standoffs
    assert counts[1] == 32  # only the table-height push is below the 2 cm top - 1 cm margin
    assert set(np.round(cands.start[:, 2], 6)) == {0.0, 0.048, 0.096, 0.144, 0.192}


def test_pushes_start_outside_the_footprint_and_aim_at_the_centre() -> None:
    rng = np.random.default_rng(0)
    poses, sizes, shapes = _random_scene(rng, 6)
    cands = push_candidates(poses, sizes, shapes, -1.0, CONFIG)
    assert len(cands) > 0
    centre = poses[cands.object_index, :2, 3]
    offset = centre - cands.start[:, :2]
    direction = np.stack([np.cos(cands.yaw), np.sin(cands.yaw)], axis=1)
    cross = offset[:, 0] * direction[:, 1] - offset[:, 1] * direction[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)  # the push line passes the centre
    assert (np.einsum("md,md->m", offset, direction) > 0).all()  # the centre lies ahead
    # Independent check of the support distance: the extreme points of each solid (box corners,
    # dense cylinder rims) in the world frame.
    corners = np.stack(np.meshgrid(*[[-1.0, 1.0]] * 3, indexing="ij"), -1).reshape(-1, 3)
    phi = np.linspace(0, 2 * np.pi, 3600, endpoint=False)
    rims = np.concatenate([np.stack([np.cos(phi), np.sin(phi), np.full_like(phi, z)], 1)
                           for z in (-1.0, 1.0)])
    dirs = np.array([[1.0, 0.0], [0.0, 1.0], [np.sqrt(0.5), -np.sqrt(0.5)]])
    for i in range(len(poses)):
        extreme = (rims if shapes[i] == ShapeClass.CYLINDER else corners) * sizes[i]
        brute = ((extreme @ poses[i, :3, :3].T)[:, :2] @ dirs.T).max(axis=0)
        got = footprint_support(poses[i:i + 1], sizes[i:i + 1], shapes[i:i + 1], dirs)[0]
        np.testing.assert_allclose(got, brute, atol=1e-5)
    # One direction per object: the diagonal of the all-pairs table.
    angle = rng.uniform(0, 2 * np.pi, len(poses))
    each = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    np.testing.assert_allclose(paired_support(poses, sizes, shapes, each),
                               np.diagonal(footprint_support(poses, sizes, shapes, each)),
                               atol=1e-15)


def test_sampling_is_seeded_and_uniform_over_objects() -> None:
    poses, sizes, shapes = _random_scene(np.random.default_rng(1), 3)
    poses[:, 2, 3] = 0.2
    cands = push_candidates(poses, sizes, shapes, 0.0, CONFIG)
    draws = [sample_push(cands, np.random.default_rng(s)) for s in range(3000)]
    assert draws[:50] == [sample_push(cands, np.random.default_rng(s)) for s in range(50)]
    share = np.bincount(cands.object_index[draws], minlength=3) / 3000
    np.testing.assert_allclose(share, 1 / 3, atol=0.04)
    empty = push_candidates(poses[:0], sizes[:0], shapes[:0], 0.0, CONFIG)
    assert sample_push(empty, np.random.default_rng(0)) == -1


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="num_directions"):
        PushSamplerConfig(num_directions=0)
    with pytest.raises(ValueError, match="height_step"):
        PushSamplerConfig(height_step=-0.1)


def test_tip_ratio_keeps_high_pushes_off_a_slender_standing_box() -> None:
    """A standing 2 x 10 x 13 cm box (the unknown set's thinnest): pushed along its 2 cm axis
    (1 cm from the centre to the edge ahead) at 4.8 cm it tips in the simulated cell. With
    tip_ratio 1 only height 0 is left along x; along y (5 cm ahead) 0 and 4.8 cm stay; the
    default (None) keeps every height below the top."""
    poses = se2_pose(0.4, 0.0, 0.0)[None]
    poses[:, 2, 3] = 0.065  # table at 0
    sizes = np.array([[0.01, 0.05, 0.065]])
    shapes = np.zeros(1, dtype=int)
    config = PushSamplerConfig(num_heights=2, tip_ratio=1.0)
    cands = push_candidates(poses, sizes, shapes, 0.0, config)
    along_x = np.isclose(np.abs(np.cos(cands.yaw)), 1.0)
    along_y = np.isclose(np.abs(np.sin(cands.yaw)), 1.0)
    assert set(np.round(cands.start[along_x, 2], 6)) == {0.0}
    assert set(np.round(cands.start[along_y, 2], 6)) == {0.0, 0.048}
    # Diagonals: the box reaches 0.01 cos45 + 0.05 sin45 = 4.24 cm ahead, below 4.8 cm.
    assert set(np.round(cands.start[~along_x & ~along_y, 2], 6)) == {0.0}
    every = push_candidates(poses, sizes, shapes, 0.0, PushSamplerConfig(num_heights=2))
    assert set(np.round(every.start[:, 2], 6)) == {0.0, 0.048}
    assert len(every) == 8 * 2 * 4 and len(cands) == 8 * 4 + 2 * 4


def test_tip_ratio_checks_the_edge_ahead_of_a_lying_cylinder() -> None:
    """A cylinder (radius 3 cm, 20 cm long) lying along base x: 10 cm ahead along x, 3 cm along
    y, 9.2 cm on the diagonals. Ratio 1.25 drops the 4.8 cm pushes across its axis only
    (4.8 > 1.25 x 3 = 3.75 cm)."""
    poses = make_pose(quat_to_matrix(np.array([[0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)]])),
                      np.array([[0.4, 0.0, 0.03]]))  # body z along base x
    sizes = np.array([[0.03, 0.03, 0.10]])
    shapes = np.full(1, ShapeClass.CYLINDER)
    cands = push_candidates(poses, sizes, shapes, 0.0,
                            PushSamplerConfig(num_heights=2, tip_ratio=1.25, top_margin=0.0))
    high = cands.start[:, 2] > 0.0
    across = np.isclose(np.abs(np.sin(cands.yaw)), 1.0)
    assert across.any() and high.sum() == 6 * 4  # 6 directions x 4 standoffs
    assert not (high & across).any()
    with pytest.raises(ValueError, match="tip_ratio"):
        PushSamplerConfig(tip_ratio=0.0)
