"""The symmetry-aware orientation error (sqpd_core.superquadrics.symmetry), its use by the
evaluator (moved / unmoved / by shape class) and by the symmetric training loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sqpd_core.data.dataset import PushTuple
from sqpd_core.data.objects import ShapeClass
from sqpd_core.dynamics.evaluation import MOVED_DISPLACEMENT_M, evaluate_models
from sqpd_core.dynamics.loss import push_loss
from sqpd_core.dynamics.static import StaticModel
from sqpd_core.geometry import make_pose, rot_z, so3_exp
from sqpd_core.superquadrics.symmetry import (
    shape_symmetry,
    symmetric_rotation_error,
    yaw_symmetry_order,
)

BOX = (np.array([0.02, 0.035, 0.05]), 0.2, 0.2)  # three different extents
SQUARE_BOX = (np.array([0.03, 0.03, 0.05]), 0.2, 0.2)  # square footprint
CUBE = (np.array([0.028, 0.028, 0.028]), 0.2, 0.2)
CYLINDER = (np.array([0.03, 0.03, 0.06]), 0.2, 1.0)  # round about body z
SPHERE = (np.array([0.03, 0.03, 0.03]), 1.0, 1.0)
TIPPED = so3_exp([np.pi / 2, 0.0, 0.0])  # body y up: lying on its side

rotations = st.lists(st.floats(-np.pi, np.pi), min_size=3, max_size=3).map(
    lambda v: so3_exp(np.asarray(v)))
angles = st.floats(-np.pi, np.pi)


def _error(shape, r_true, r_pred) -> float:
    return float(symmetric_rotation_error(r_true, r_pred, shape_symmetry(*shape)))


def test_group_sizes() -> None:
    assert len(shape_symmetry(*BOX).rotations) == 4  # identity + three 180 deg turns
    assert len(shape_symmetry(*SQUARE_BOX).rotations) == 8  # + the 90 deg turns about z
    assert len(shape_symmetry(*CUBE).rotations) == 24  # the whole cube group
    assert shape_symmetry(*CYLINDER).continuous_axes == (2,)
    assert shape_symmetry(*SPHERE).continuous_axes == (0, 1, 2)
    # Equal extents but different exponents: x <-> z is no symmetry of a rounded cube.
    assert len(shape_symmetry(np.array([0.03, 0.03, 0.03]), 0.2, 0.6).rotations) == 8
    with pytest.raises(ValueError, match="half-extents"):
        shape_symmetry(np.array([0.03, -0.01, 0.02]), 0.2, 0.2)


@settings(max_examples=60, deadline=None)
@given(rotations, rotations, st.sampled_from([BOX, SQUARE_BOX, CUBE, CYLINDER]))
def test_error_is_a_symmetric_invariant_distance(r1, a, shape) -> None:
    """Zero on itself and on every symmetry; the same from either side; unchanged when the
    world is rotated; within [0, 180] deg, and never above the plain geodesic angle."""
    symmetry = shape_symmetry(*shape)
    for s in symmetry.rotations:
        assert _error(shape, r1, r1 @ s) == pytest.approx(0.0, abs=1e-5)
    r2 = a @ r1
    forward, backward = _error(shape, r1, r2), _error(shape, r2, r1)
    assert forward == pytest.approx(backward, abs=1e-6)
    assert _error(shape, a @ r1, a @ r2) == pytest.approx(forward, abs=1e-6)
    plain = np.degrees(np.arccos(np.clip((np.trace(r1.T @ r2) - 1) / 2, -1, 1)))
    assert 0.0 <= forward <= plain + 1e-6


@given(angles)
def test_turns_about_the_vertical(theta) -> None:
    """A box's yaw error is its turn modulo 180 deg (90 deg for a square footprint); an
    upright cylinder's spin costs nothing; a sphere never has an error."""
    r = rot_z(theta)
    deg = np.degrees(abs(theta))
    assert _error(BOX, np.eye(3), r) == pytest.approx(min(deg, 180 - deg), abs=1e-5)
    mod90 = deg % 90.0
    assert _error(SQUARE_BOX, np.eye(3), r) == pytest.approx(min(mod90, 90 - mod90), abs=1e-5)
    assert _error(CYLINDER, np.eye(3), r) == pytest.approx(0.0, abs=1e-6)
    assert _error(SPHERE, np.eye(3), r @ TIPPED) == 0.0


def test_a_tipping_cylinder_counts_its_tilt_only() -> None:
    spin = rot_z(1.0)
    tilt = so3_exp([np.radians(20.0), 0.0, 0.0])
    assert _error(CYLINDER, np.eye(3), tilt @ spin) == pytest.approx(20.0, abs=1e-6)
    # Upside down is the same cylinder (its flat ends look alike).
    assert _error(CYLINDER, np.eye(3), so3_exp([np.pi, 0.0, 0.0])) == pytest.approx(0.0,
                                                                                  abs=1e-6)


def test_yaw_symmetry_order_depends_on_how_the_object_stands() -> None:
    box, square, cylinder = (shape_symmetry(*s) for s in (BOX, SQUARE_BOX, CYLINDER))
    assert yaw_symmetry_order(rot_z(0.3), box) == 2
    assert yaw_symmetry_order(rot_z(0.3), square) == 4
    assert yaw_symmetry_order(rot_z(0.3) @ TIPPED, square) == 2  # a 3 x 5 face down
    assert yaw_symmetry_order(rot_z(0.3), cylinder) == 0
    assert yaw_symmetry_order(rot_z(0.3) @ TIPPED, cylinder) == 2  # lying: only the flip
    assert yaw_symmetry_order(so3_exp([0.3, 0.2, 0.0]), box) == 1  # tilted: no turn is one


# --- the evaluator ---------------------------------------------------------------------------

TABLE_Z = 0.243


def _pose(x: float, yaw_deg: float) -> np.ndarray:
    return make_pose(rot_z(np.radians(yaw_deg)), np.array([x, 0.0, TABLE_Z + 0.03]))


def _scene() -> PushTuple:
    """A box pushed 3 cm and turned 10 deg; a cylinder that spins 40 deg in place; a box that
    stays put."""
    sizes = np.stack([BOX[0], CYLINDER[0], BOX[0]])
    return PushTuple(
        names=np.array(["a", "b", "c"]),
        shape_class=np.array([ShapeClass.BOX, ShapeClass.CYLINDER, ShapeClass.BOX], np.uint8),
        sizes=sizes, e1=np.array([0.2, 0.2, 0.2]), e2=np.array([0.2, 1.0, 0.2]),
        poses_before=np.stack([_pose(0.3, 0.0), _pose(0.4, 0.0), _pose(0.5, 0.0)]),
        poses_after=np.stack([_pose(0.33, 10.0), _pose(0.4, 40.0), _pose(0.5, 0.0)]),
        push_start=np.array([0.25, 0.0, TABLE_Z + 0.015]), push_yaw=np.array(0.0),
        push_distance=np.array(0.1), table_z=np.array(TABLE_Z),
        cloud=np.zeros((0, 3), np.float32), cloud_labels=np.zeros(0, np.uint8),
        seed=np.array(0), sequence=np.array(0), step=np.array(0))


def test_evaluator_splits_moved_unmoved_and_shape_classes() -> None:
    assert MOVED_DISPLACEMENT_M == 0.005
    entry = evaluate_models({"static": StaticModel()}, [_scene()])["models"]["static"]
    # Moved: only the pushed box (the spinning cylinder did not move, up to its symmetry).
    assert entry["moved"]["count"] == 1 and entry["unmoved"]["count"] == 2
    assert entry["moved"]["pos_err_cm"] == pytest.approx(3.0)
    assert entry["moved"]["rot_sym_err_deg"] == pytest.approx(10.0)
    # Raw yaw counts the cylinder's 40 deg spin, the symmetry-aware error does not.
    assert entry["rot_err_deg"] == pytest.approx(50.0 / 3)
    assert entry["rot_sym_err_deg"] == pytest.approx(10.0 / 3)
    cylinder = entry["by_shape_class"]["cylinder"]
    assert cylinder["count"] == 1 and cylinder["rot_err_deg"] == pytest.approx(40.0)
    assert cylinder["rot_sym_err_deg"] == pytest.approx(0.0, abs=1e-6)
    assert cylinder["moved"]["count"] == 0 and cylinder["moved"]["pos_err_cm"] is None
    assert entry["by_shape_class"]["box"]["moved"]["count"] == 1


# --- the symmetric loss ----------------------------------------------------------------------


def test_symmetric_loss_ignores_symmetric_turns() -> None:
    """Order 2: a 180 deg miss costs nothing; order 0: any miss costs nothing (and sends no
    gradient); order 1 equals the cosine form; small misses cost delta^2 / 2 for every order."""
    miss = torch.tensor([np.pi, 1.0, 0.7, 0.01, 0.01, 0.01], dtype=torch.float32)
    order = torch.tensor([2, 0, 1, 1, 2, 4])
    angle = miss.clone().requires_grad_(True)
    direction = torch.stack([torch.cos(angle), torch.sin(angle)], dim=1)
    target = torch.zeros(6, 3)
    position = torch.zeros(6, 2)
    per_sample = []
    for i in range(6):
        _, _, ori = push_loss(position[i:i + 1], direction[i:i + 1], target[i:i + 1],
                              orientation_weight=1.0, orientation_loss="symmetric",
                              yaw_order=order[i:i + 1])
        per_sample.append(ori)
    values = torch.stack(per_sample)
    assert values[0].item() == pytest.approx(0.0, abs=1e-6)
    assert values[1].item() == 0.0
    assert values[2].item() == pytest.approx(1 - np.cos(0.7), rel=1e-5)
    for v in values[3:]:
        assert v.item() == pytest.approx(0.01 ** 2 / 2, rel=1e-3)
    values[1].backward()
    assert angle.grad is not None and angle.grad[1].item() == 0.0
    with pytest.raises(ValueError, match="yaw_order"):
        push_loss(position, direction, target, orientation_weight=1.0,
                  orientation_loss="symmetric")
