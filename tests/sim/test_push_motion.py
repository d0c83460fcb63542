"""The executor's push and grasp trajectories (sqpd_core.planning.trajectory, through the safety
envelope) run by the simulated Panda's joint_trajectory_controller (real PyBullet physics):
the tool follows the commanded push line, a box in front moves; and how often the push
candidates of real random scenes have no plan, next to the simulator's own push planner."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator

import numpy as np
import pytest

from sim_bridge.cell.config import CameraConfig, CellConfig
from sim_bridge.cell.world import SimWorld
from sim_bridge.push import PushConfig, PushPlan, plan_push
from sqpd_core.data.objects import ObjectSpec, ShapeClass
from sqpd_core.geometry.transforms import make_pose, rot_z
from sqpd_core.planning.push_sampler import PushSamplerConfig, push_candidates
from sqpd_core.planning.safety import SafetyConfig, SafetyEnvelope
from sqpd_core.planning.trajectory import ArmTrajectory, GraspMotion, MotionConfig, MotionPlanner

pytestmark = pytest.mark.sim

CELL = CellConfig()
TABLE_Z = CELL.geometry.table_z
CAPTURE = np.asarray(CELL.capture_joints)
BOX5 = ObjectSpec("box_5cm", ShapeClass.BOX, (0.05, 0.05, 0.05))


@pytest.fixture
def world() -> Iterator[SimWorld]:
    with SimWorld(CELL, CameraConfig()) as w:
        yield w


@pytest.fixture(scope="module")
def planner() -> MotionPlanner:
    return MotionPlanner(MotionConfig())


@pytest.fixture(scope="module")
def envelope() -> SafetyEnvelope:
    return SafetyEnvelope(SafetyConfig())


def run(world: SimWorld, trajectory: ArmTrajectory, timeout: float = 3.0) -> np.ndarray:
    """Send ``trajectory`` to the simulated JTC and step until it is done; the (S, 3) tool-tip
    positions [m] of every physics step, paired with the steps' times from the send."""
    robot = world.robot
    robot.set_trajectory(list(trajectory.joint_names), trajectory.times, trajectory.positions,
                         trajectory.velocities)
    dt = CELL.time_step
    tips = []
    for _ in range(math.ceil((trajectory.duration + timeout) / dt)):
        world.step()
        tips.append(robot.tool_pose()[:3, 3])
        if len(tips) * dt > trajectory.duration and robot.trajectory_done():
            break
    assert robot.trajectory_done()
    return np.array(tips)


def line_error(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(S,) distances [m] of ``points`` (S, 3) from the segment a-b."""
    ab = b - a
    s = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(a + s[:, None] * ab - points, axis=1)


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, -3 * math.pi / 4])
def test_a_planned_push_follows_its_line_and_moves_the_box(
        world: SimWorld, planner: MotionPlanner, envelope: SafetyEnvelope, yaw: float) -> None:
    """A 5 cm box, a push 1 cm behind its face at 1 cm height, from the capture pose and back.
    Measured tool-tip distance from the commanded push line while pushing: max 0.4-1.0 mm,
    RMS 0.17-0.18 mm, the line's end reached within 0.3 mm; the box travels 6-10 cm."""
    pose = make_pose(rot_z(yaw), [0.42, 0.0, TABLE_Z + 0.025])
    world.spawn_objects([BOX5], pose[None])
    world.robot.reset_joints(CAPTURE, gripper_width=0.0)
    world.step(round(0.5 / CELL.time_step))
    before = world.object_poses()[0]
    direction = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    start = before[:3, 3] - 0.035 * direction
    start[2] = TABLE_Z + 0.01
    plan = planner.push(start, yaw, 0.1, CAPTURE, CAPTURE)
    assert isinstance(plan, ArmTrajectory), plan
    assert envelope.check(plan) is None
    tips = run(world, plan)
    push = np.flatnonzero([p == "push" for p in plan.phases])
    t0, t1 = plan.times[push[0] - 1], plan.times[push[-1]]
    times = CELL.time_step * np.arange(1, len(tips) + 1)
    pushing = tips[(times >= t0) & (times <= t1)]
    a, b = plan.tool_targets[push[0] - 1], plan.tool_targets[push[-1]]
    error = line_error(pushing, a, b)
    print(f"yaw {yaw:+.2f}: tool-path error while pushing max {error.max() * 1e3:.2f} mm, "
          f"RMS {np.sqrt(np.mean(error**2)) * 1e3:.2f} mm; line end reached within "
          f"{np.linalg.norm(pushing[-1] - b) * 1e3:.2f} mm")
    assert error.max() < 0.005
    moved = (world.object_poses()[0][:3, 3] - before[:3, 3]) @ direction
    assert 0.06 < moved < 0.10
    assert np.abs(world.robot.joint_positions()[:7] - CAPTURE).max() < 0.01


def test_a_planned_grasp_lifts_a_small_box(world: SimWorld, planner: MotionPlanner,
                                           envelope: SafetyEnvelope) -> None:
    """A top grasp of a 5 cm box, 2 cm below its top; the fingers close on it (the sim's
    motor force), the lift raises it by about the lift height (measured: fingers at 52 mm,
    box 99.8 mm up)."""
    world.spawn_objects([BOX5], make_pose(rot_z(0.3), [0.45, 0.05, TABLE_Z + 0.025])[None])
    world.robot.reset_joints(CAPTURE, gripper_width=0.08)
    world.step(round(0.5 / CELL.time_step))
    box = world.object_poses()[0]
    hand = np.eye(4)
    hand[:3, :3] = rot_z(0.3) @ np.diag([1.0, -1.0, -1.0])  # top-down, fingers across body y
    hand[:3, 3] = box[:3, 3] + (0.0, 0.0, 0.025 - 0.02 + MotionConfig().gripper.tcp_offset)
    motion = planner.grasp(hand, CAPTURE, 0.10, 0.10)
    assert isinstance(motion, GraspMotion), motion
    assert envelope.check(motion.reach) is None and envelope.check(motion.lift) is None
    run(world, motion.reach)
    world.robot.set_gripper(0.0)
    world.step(round(1.0 / CELL.time_step))
    width = world.robot.gripper_width()
    assert 0.045 < width < 0.055  # stopped on the 5 cm box
    run(world, motion.lift)
    rise = world.object_poses()[0][2, 3] - box[2, 3]
    print(f"grasp: fingers stopped at {width * 1e3:.1f} mm, box lifted {rise * 1e3:.1f} mm")
    assert 0.08 < rise < 0.11


@pytest.mark.parametrize("grasp", [False, True])
def test_only_the_finger_pads_lift_a_heavy_box(world: SimWorld, planner: MotionPlanner,
                                               grasp: bool) -> None:
    """A top grasp across the 4 cm side of a 10 x 4 x 10 cm box (0.29 kg): with the push
    contact's friction (0.1 x 0.4) the 20 N fingers cannot hold it, with the pads' (1.0 x 0.4,
    ``set_gripper(grasp=True)``) it rises by about the lift height."""
    box = ObjectSpec("box_heavy", ShapeClass.BOX, (0.10, 0.04, 0.10))
    world.spawn_objects([box], make_pose(np.eye(3), [0.45, 0.0, TABLE_Z + 0.05])[None])
    world.robot.reset_joints(CAPTURE, gripper_width=0.08)
    world.step(round(0.5 / CELL.time_step))
    start = world.object_poses()[0]
    hand = np.eye(4)
    hand[:3, :3] = np.diag([1.0, -1.0, -1.0])  # top-down, fingers along base y
    hand[:3, 3] = start[:3, 3] + (0.0, 0.0, 0.05 - 0.02 + MotionConfig().gripper.tcp_offset)
    motion = planner.grasp(hand, CAPTURE, 0.10, 0.10)
    assert isinstance(motion, GraspMotion), motion
    run(world, motion.reach)
    world.robot.set_gripper(0.0, grasp=grasp)
    world.step(round(1.0 / CELL.time_step))
    assert 0.035 < world.robot.gripper_width() < 0.045  # stopped on the 4 cm side
    run(world, motion.lift)
    rise = world.object_poses()[0][2, 3] - start[2, 3]
    print(f"grasp={grasp}: box lifted {rise * 1e3:.1f} mm")
    assert (0.08 < rise < 0.11) if grasp else rise < 0.02


@pytest.mark.slow
def test_push_candidates_of_random_scenes_have_plans_where_the_sim_has(
        world: SimWorld, planner: MotionPlanner, envelope: SafetyEnvelope) -> None:
    """Every push candidate (appendix D.1 grid, 10 cm) of 5 seeded scenes (known set, 3
    objects), planned from the capture pose and back: how many have no IK plan or are refused
    by the envelope. Measured: 1056 candidates, 936 planned and passed, 99 without IK for the
    approach pose, 21 for the descent (11.4 %), no envelope refusal. On every 5th candidate the
    simulator's own push planner (PyBullet IK) is run too; it fails about as often (123 of all
    1056 when run on every one)."""
    sampler = PushSamplerConfig()
    outcomes: Counter[str] = Counter()
    compared: Counter[str] = Counter()
    for seed in range(5):
        assert world.random_drop("known", 3, np.random.default_rng(seed))
        specs, poses = world.object_specs, world.object_poses()
        sizes = np.array([s.half_extents for s in specs])
        shapes = np.array([s.shape for s in specs])
        cand = push_candidates(poses, sizes, shapes, TABLE_Z, sampler)
        plans = planner.push_batch(cand.start, cand.yaw, np.full(len(cand), 0.1), CAPTURE,
                                   CAPTURE)
        for i, plan in enumerate(plans):
            verdict = envelope.check(plan) if isinstance(plan, ArmTrajectory) else plan.reason
            outcomes["ok" if verdict is None else verdict.split(":")[0]] += 1
            if i % 5 == 0:
                sim = plan_push(world.robot, cand.start[i], float(cand.yaw[i]), 0.1,
                                PushConfig(), CAPTURE, CAPTURE)
                compared["executor"] += verdict is None
                compared["sim"] += isinstance(sim, PushPlan)
                compared["candidates"] += 1
    total = sum(outcomes.values())
    print(f"push candidates of 5 scenes: {total}; executor outcomes {dict(outcomes)}; on "
          f"{compared['candidates']} of them planned by the executor {compared['executor']}, "
          f"by the sim's planner {compared['sim']}")
    assert outcomes["ok"] >= 0.85 * total
    assert compared["executor"] >= compared["sim"] - 0.02 * compared["candidates"]
