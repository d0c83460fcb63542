"""Tests for sim_bridge.push: the SQPD-Net push primitive in the simulated cell (real physics).

The scenes are built in the project's SimWorld (default cell: table top at 0.243 m, workspace
x in [0.149, 0.661], y in [-0.256, 0.256]) with objects spawned at rest on the table. Expected
outcomes are physical: a 5 cm box pushed 10 cm from 1 cm behind its face travels roughly
8-9 cm along the push direction; a descent onto a box hits it; a target 1.5 m away is out of
the Panda's reach.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from sim_bridge.cell.config import CameraConfig, CellConfig
from sim_bridge.cell.world import SimWorld
from sim_bridge.push import (
    PHASES,
    PushConfig,
    PushFailure,
    PushPlan,
    PushReason,
    execute_push,
    plan_push,
    push_tool_pose,
)
from sqpd_core.data.objects import ObjectSpec, ShapeClass
from sqpd_core.geometry.transforms import make_pose, rot_z

pytestmark = pytest.mark.sim

CELL = CellConfig()
TABLE_Z = CELL.geometry.table_z
CAPTURE = np.asarray(CELL.capture_joints)
BOX5 = ObjectSpec("box_5cm", ShapeClass.BOX, (0.05, 0.05, 0.05))
FAST = PushConfig(fast_transit=True)


def spawn(world: SimWorld, spec: ObjectSpec, x: float, y: float, yaw: float = 0.0) -> None:
    """Put an object on the table at rest, arm at the capture pose."""
    pose = make_pose(rot_z(yaw), [x, y, TABLE_Z + spec.extents[2] / 2.0])
    world.spawn_objects([spec], pose[None])
    world.robot.reset_joints(CAPTURE)
    world.step(round(0.5 / CELL.time_step))


def push_start(center: np.ndarray, yaw: float, standoff: float, height: float) -> np.ndarray:
    """Push point ``standoff`` behind ``center`` against the push direction, ``height`` up."""
    direction = np.array([math.cos(yaw), math.sin(yaw)])
    return np.array([*(center[:2] - standoff * direction), TABLE_Z + height])


@pytest.fixture
def world() -> Iterator[SimWorld]:
    with SimWorld(CELL, CameraConfig()) as w:
        yield w


@pytest.mark.parametrize(
    "yaw, fast_transit", [(0.0, False), (math.pi / 2, True), (-3 * math.pi / 4, True)]
)
def test_push_moves_a_box_along_the_push_direction(
    world: SimWorld, yaw: float, fast_transit: bool
) -> None:
    spawn(world, BOX5, 0.42, 0.0, yaw=yaw)  # a face square to the push direction
    before = world.object_poses()[0]
    start = push_start(before[:3, 3], yaw, 0.025 + 0.01, 0.0)  # 1 cm behind that face
    result = execute_push(world, start, yaw, 0.10, PushConfig(fast_transit=fast_transit), CAPTURE)
    assert result.success, result.message
    assert result.reason == PushReason.OK
    after = world.object_poses()[0]
    delta = after[:3, 3] - before[:3, 3]
    direction = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    along = float(delta @ direction)
    lateral = float(np.linalg.norm(delta[:2] - along * direction[:2]))
    assert 0.05 < along < 0.10  # ~10 cm travel minus the 1 cm gap and the finger geometry
    assert lateral < 0.015
    assert abs(delta[2]) < 5e-4  # slid, did not tip
    assert list(result.phase_steps) == [
        "approach",
        "descend",
        "push",
        "retreat",
        "return",
        "settle",
    ]
    assert result.steps == sum(result.phase_steps.values())
    assert result.phase_times["push"] == pytest.approx(0.10 / 0.05, abs=0.05)
    if fast_transit:  # transit teleported: no steps, arm exactly at the capture pose
        assert result.phase_steps["approach"] == result.phase_steps["return"] == 0
        np.testing.assert_allclose(world.robot.joint_positions()[:7], CAPTURE, atol=1e-4)
    else:
        assert result.phase_steps["approach"] > 0 and result.phase_steps["return"] > 0
        error = np.abs(world.robot.joint_positions()[:7] - CAPTURE)
        assert np.max(error) <= world.robot.config.tracking_tolerance


def test_push_replay_from_a_saved_state_is_identical(world: SimWorld) -> None:
    spawn(world, BOX5, 0.40, 0.05, yaw=0.3)
    spawn(world, BOX5, 0.50, -0.05)
    center = world.object_poses()[0, :3, 3]
    start = push_start(center, math.pi / 4, 0.05, 0.01)
    state = world.save_state()
    first = execute_push(world, start, math.pi / 4, None, FAST, CAPTURE)
    poses_first = world.object_poses()
    joints_first = world.robot.joint_positions()
    world.restore_state(state)
    second = execute_push(world, start, math.pi / 4, None, FAST, CAPTURE)
    assert first.success, first.message
    assert first == second
    np.testing.assert_array_equal(world.object_poses(), poses_first)
    np.testing.assert_array_equal(world.robot.joint_positions(), joints_first)
    assert np.linalg.norm(poses_first[0, :2, 3] - center[:2]) > 0.03  # it did push


def test_descent_onto_an_object_is_rejected(world: SimWorld) -> None:
    spawn(world, BOX5, 0.45, 0.0)
    center = world.object_poses()[0, :3, 3]
    start = push_start(center, 0.0, 0.0, 0.01)  # push point inside the box: the tool lands on it
    result = execute_push(world, start, 0.0, None, FAST, CAPTURE)
    assert not result.success
    assert result.reason == PushReason.COLLISION_ON_DESCENT
    assert "moved" in result.message and "mm" in result.message
    assert "push" not in result.phase_steps  # stopped before pushing


def test_push_out_of_reach_fails_ik_without_moving_anything(world: SimWorld) -> None:
    spawn(world, BOX5, 0.45, 0.0)
    before = world.object_poses()
    joints = world.robot.joint_positions()
    result = execute_push(world, [1.5, 0.0, TABLE_Z], 0.0, None, FAST, CAPTURE)
    assert not result.success
    assert result.reason == PushReason.IK_APPROACH
    assert "no IK" in result.message
    assert result.steps == 0
    np.testing.assert_array_equal(world.object_poses(), before)
    np.testing.assert_array_equal(world.robot.joint_positions(), joints)


def test_toppled_object_is_rejected(world: SimWorld) -> None:
    tall = ObjectSpec("tall_thin_box", ShapeClass.BOX, (0.024, 0.15, 0.19))
    spawn(world, tall, 0.42, 0.0)
    center = world.object_poses()[0, :3, 3]
    start = push_start(center, 0.0, 0.012 + 0.01, 0.15)  # high on the thin side: it tips over
    result = execute_push(world, start, 0.0, None, FAST, CAPTURE)
    assert result.reason == PushReason.OBJECT_HEIGHT_CHANGED, result.message
    assert "height changed" in result.message


def test_object_pushed_out_of_the_workspace_is_rejected(world: SimWorld) -> None:
    spawn(world, BOX5, 0.42, 0.21)  # 4.6 cm from the +y workspace edge, table goes on
    center = world.object_poses()[0, :3, 3]
    start = push_start(center, math.pi / 2, 0.035, 0.0)
    result = execute_push(world, start, math.pi / 2, None, FAST, CAPTURE)
    assert result.reason == PushReason.OBJECT_LEFT_WORKSPACE, result.message
    assert world.object_poses()[0, 1, 3] > CELL.workspace_bounds[1, 1]


def test_plan_geometry_and_timing(world: SimWorld) -> None:
    config = PushConfig()
    start, yaw = np.array([0.40, -0.05, TABLE_Z + 0.02]), math.radians(30.0)
    plan = plan_push(world.robot, start, yaw, 0.10, config, CAPTURE)
    assert isinstance(plan, PushPlan)
    assert tuple(p.name for p in plan.phases) == PHASES
    assert PHASES == ("approach", "descend", "push", "retreat", "return")
    # Tool orientation: hand z axis 15 deg off straight down, leaning into the push direction.
    axis = plan.start_tool_pose[:3, 2]
    direction = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    assert math.degrees(math.acos(-axis[2])) == pytest.approx(15.0, abs=1e-6)
    assert axis @ direction > 0.0
    # The tool axis passes through the push point, tip_standoff behind it.
    np.testing.assert_allclose(plan.start_tool_pose[:3, 3] + config.tip_standoff * axis, start)
    np.testing.assert_allclose(
        plan.start_tool_pose, push_tool_pose(start, yaw, config, plan.flipped)
    )
    push = plan.phase("push")
    assert len(push.times) == config.num_via_points == 10
    np.testing.assert_allclose(
        np.diff(push.tool_positions, axis=0), np.tile(0.01 * direction, (9, 1)), atol=1e-12
    )
    np.testing.assert_allclose(push.times, 0.2 * np.arange(1, 11))  # 1 cm per 0.2 s
    descend = plan.phase("descend")
    np.testing.assert_allclose(descend.tool_positions[-1], plan.start_tool_pose[:3, 3])
    assert descend.tool_positions[0, 2] - descend.tool_positions[-1, 2] < config.approach_height
    for phase in plan.phases:
        np.testing.assert_array_equal(phase.velocities[-1], 0.0)  # JTC: zero final velocity
        assert np.all(np.diff(phase.times) > 0.0)
        for q, tip in zip(phase.positions, phase.tool_positions, strict=True):
            np.testing.assert_allclose(world.robot.tool_pose(q)[:3, 3], tip, atol=1e-3)
    np.testing.assert_allclose(plan.phase("return").positions[-1], CAPTURE)
    # A push line running out of reach fails on the push, not before.
    far = plan_push(world.robot, [0.70, 0.0, TABLE_Z], 0.0, 0.5, config, CAPTURE)
    assert isinstance(far, PushFailure)
    assert far.reason == PushReason.IK_PUSH
    bad = plan_push(world.robot, [np.nan, 0.0, TABLE_Z], 0.0, None, config, CAPTURE)
    assert isinstance(bad, PushFailure) and bad.reason == PushReason.INVALID_INPUT


@pytest.mark.parametrize(
    "changes",
    [
        {"distance": 0.0},
        {"num_via_points": 0},
        {"pitch": math.pi / 2},
        {"push_speed": -0.05},
        {"gripper_width": 0.1},
        {"collision_tolerance": float("nan")},
        {"tip_standoff": -0.01},
    ],
)
def test_push_config_rejects_bad_values(changes: dict) -> None:
    with pytest.raises(ValueError):
        PushConfig(**changes)
