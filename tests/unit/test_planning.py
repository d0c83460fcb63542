"""Planning core: gripper sweep check, grasps + IK, task costs and the MPC (shipped SQPD-Net)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from sqpd_core.cell import DEFAULT_CAPTURE_JOINTS, CellGeometry
from sqpd_core.data.objects import ShapeClass
from sqpd_core.dynamics.interface import DynamicsModel, ObjectSet
from sqpd_core.dynamics.registry import create_backend
from sqpd_core.dynamics.rollout import ActionFrame, resolve_pushes
from sqpd_core.geometry import pose_to_pos_quat, received_pose, se2_pose
from sqpd_core.kinematics.franka import arm_model
from sqpd_core.kinematics.ik import IKConfig, solve_hand_ik_seeded
from sqpd_core.planning.costs import (
    EDGE_TOLERANCE,
    Task,
    TaskKind,
    edge_advance,
    goal_assignment,
    moving_cost,
    singulation_cost,
    staging_gap,
    task_cost,
    task_done,
)
from sqpd_core.planning.grasp import (
    GRASP_IK,
    GraspChoice,
    GraspConfig,
    GraspKind,
    GraspPlanner,
    grasp_candidates,
    scene_grasp_candidates,
)
from sqpd_core.planning.gripper import (
    CollisionConfig,
    GripperModel,
    Scene,
    push_collision,
    push_hand_poses,
    sweep_collision,
)
from sqpd_core.planning.mpc import MPCConfig, plan_push, slender_objects
from sqpd_core.planning.push_sampler import PushSamplerConfig, push_candidates
from sqpd_core.planning.safety import SafetyConfig, SafetyEnvelope
from sqpd_core.planning.trajectory import MotionConfig, MotionPlanner, PlanFailure
from sqpd_core.superquadrics import implicit_function, superquadric_mesh

CELL = CellGeometry()
TABLE_Z = CELL.table_z
BOX = 0


@pytest.fixture(scope="module")
def sqpdnet() -> DynamicsModel:
    return create_backend("sqpdnet", precision="float32", num_threads=1)


@pytest.fixture(scope="module")
def planner() -> GraspPlanner:
    return GraspPlanner(GraspConfig())


def boxes(xy: list[tuple[float, float]], halves: list[tuple[float, float, float]],
          yaws: list[float] | None = None) -> ObjectSet:
    """Boxes resting on the cell's table at ``xy`` [m] with half-extents ``halves`` [m]."""
    x, y = np.array(xy, dtype=np.float64).T
    poses = se2_pose(x, y, np.zeros(len(x)) if yaws is None else np.array(yaws))
    sizes = np.array(halves, dtype=np.float64)
    poses[:, 2, 3] = TABLE_Z + sizes[:, 2]
    n = len(sizes)
    return ObjectSet(poses, sizes, np.full(n, 0.2), np.full(n, 0.2), TABLE_Z)


def scene_of(objects: ObjectSet, k: int = 1) -> Scene:
    return Scene(np.broadcast_to(objects.poses, (k, *objects.poses.shape)), objects.sizes,
                 objects.e1, objects.e2, objects.table_z)


def one_push(objects: ObjectSet, start: tuple[float, float, float], yaw: float,
             target: int) -> bool:
    """Whether the push sweep check rejects one push."""
    shapes = np.zeros(objects.num_objects, dtype=np.int64)
    return bool(push_collision(scene_of(objects), shapes, np.array([start]), np.array([yaw]),
                               np.array([target]), CollisionConfig())[0])


# --- gripper sweep ---------------------------------------------------------------------------


def test_a_push_whose_free_travel_passes_through_another_object_is_rejected() -> None:
    target = ((0.45, 0.0), (0.02, 0.02, 0.03))
    start = (0.45 - 0.02 - 0.075, 0.0, TABLE_Z + 0.01)  # 7.5 cm behind the box, pushing +x
    alone = boxes([target[0]], [target[1]])
    assert not one_push(alone, start, 0.0, 0)
    # A 1.6 cm thin plate standing between the start and the box, clear of the descent.
    blocked = boxes([target[0], (0.395, 0.0)], [target[1], (0.008, 0.05, 0.03)])
    assert one_push(blocked, start, 0.0, 0)
    beside = boxes([target[0], (0.395, 0.17)], [target[1], (0.008, 0.05, 0.03)])
    assert not one_push(beside, start, 0.0, 0)  # the same plate off the push line


def test_descent_onto_an_object_and_a_push_below_the_table_are_rejected() -> None:
    objects = boxes([(0.45, 0.0), (0.37, 0.0)], [(0.02, 0.02, 0.02), (0.03, 0.03, 0.08)])
    start = (0.45 - 0.02 - 0.035, 0.0, TABLE_Z)
    assert one_push(objects, start, 0.0, 0)  # the hand comes down on the tall box behind
    clear = boxes([(0.45, 0.0)], [(0.02, 0.02, 0.02)])
    assert not one_push(clear, start, 0.0, 0)
    assert one_push(clear, (start[0], 0.0, TABLE_Z - 0.01), 0.0, 0)  # fingers into the table


def test_the_sweep_check_follows_the_executed_push_primitive() -> None:
    push = pytest.importorskip("sim_bridge.push")
    from sim_bridge.cell.robot_config import TOOL_TIP_OFFSET

    tool, gripper = CollisionConfig().tool, GripperModel()
    config = push.PushConfig()  # its tool geometry defaults come from PushToolConfig
    start, yaw = np.array([0.41, -0.07, TABLE_Z + 0.048]), 0.7
    hand = push_hand_poses(start[None], np.array([yaw]), tool, gripper)[0]
    tip = push.push_tool_pose(start, yaw, config)
    np.testing.assert_allclose(hand @ np.array([0, 0, TOOL_TIP_OFFSET, 1.0]), tip[:, 3],
                               atol=1e-12)
    np.testing.assert_allclose(hand[:3, :3], tip[:3, :3], atol=1e-12)
    np.testing.assert_allclose(gripper.tool_tip(np.stack([hand, hand])), [tip[:3, 3]] * 2,
                               atol=1e-12)


def brute_force_sweep(hand_start: np.ndarray, direction: np.ndarray, length: np.ndarray,
                      width: float, scene: Scene, check: np.ndarray,
                      config: CollisionConfig) -> np.ndarray:
    """The sweep test of the gripper module's docstring, every point of every pose, no pruning."""
    step, margin = config.sweep_step, config.object_margin
    centers, halves = config.gripper.boxes(width)
    points = config.gripper.box_points(width)
    hit = np.zeros(len(length), dtype=bool)
    for k in range(len(length)):
        ts = list(np.arange(0.0, length[k], step)) + [length[k]]
        for t in ts:
            rotation, position = hand_start[k, :3, :3], hand_start[k, :3, 3] + t * direction[k]
            for n in np.flatnonzero(check[k]):
                pose, size = scene.poses[k, n], scene.sizes[n]
                resolution = max(2, math.ceil(2 * float(np.max(size)) / config.object_resolution))
                body, _ = superquadric_mesh(size, scene.e1[n], scene.e2[n], resolution)
                surface = body @ pose[:3, :3].T + pose[:3, 3]
                for b in range(len(centers)):
                    world = points[b] @ rotation.T + position
                    local = (world - pose[:3, 3]) @ pose[:3, :3]
                    inside = implicit_function(local, size + margin, scene.e1[n], scene.e2[n]) < 1
                    in_box = (surface - position) @ rotation - centers[b]
                    contained = np.all(np.abs(in_box) <= halves[b] + margin, axis=1)
                    hit[k] |= bool(inside.any() or contained.any())
    return hit


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_the_pruned_sweep_check_equals_testing_every_point(seed: int) -> None:
    """sweep_collision's sphere / box prefilters and its point mask change no answer, for
    tilted boxes and cylinders in any orientation near arbitrary tilted sweeps."""
    rng = np.random.default_rng(seed)
    n, k = int(rng.integers(1, 4)), 6
    sizes = rng.uniform(0.008, 0.06, (n, 3))
    e2 = rng.choice([0.2, 1.0], n)
    poses = np.tile(np.eye(4), (k, n, 1, 1))
    for i in range(k):
        for j in range(n):
            q = rng.normal(size=4)
            poses[i, j, :3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
            poses[i, j, :3, 3] = [0.45, 0.0, TABLE_Z + 0.05] + rng.uniform(-0.06, 0.06, 3)
    scene = Scene(poses, sizes, rng.uniform(0.2, 1.0, n), e2, TABLE_Z)
    hand = np.tile(np.eye(4), (k, 1, 1))
    for i in range(k):
        q = rng.normal(size=4)
        hand[i, :3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
        hand[i, :3, 3] = [0.45, 0.0, TABLE_Z + 0.05] + rng.uniform(-0.2, 0.2, 3)
    direction = rng.normal(size=(k, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    length = rng.uniform(0.0, 0.12, k)
    check = rng.random((k, n)) < 0.8
    width = float(rng.choice([0.0, 0.08]))
    config = CollisionConfig()
    expected = brute_force_sweep(hand, direction, length, width, scene, check, config)
    np.testing.assert_array_equal(
        sweep_collision(hand, direction, length, width, scene, check, config), expected)


# --- grasps and IK ---------------------------------------------------------------------------


def test_an_object_wider_than_the_hand_every_way_has_no_grasp(planner: GraspPlanner) -> None:
    wide = boxes([(0.45, 0.05)], [(0.045, 0.05, 0.04)])
    assert len(grasp_candidates(wide.poses[0], wide.sizes[0], ShapeClass.BOX,
                                planner.config)) == 0
    assert planner.terminal_cost(scene_of(wide), 0)[0] == 1.0


def test_grasps_across_a_cylinders_round_section_close_through_its_axis() -> None:
    config = GraspConfig()
    pose = se2_pose(np.array([0.45]), np.array([0.05]), np.array([0.7]))[0]
    pose[2, 3] = TABLE_Z + 0.05
    size = np.array([0.03, 0.03, 0.05])  # a standing 6 cm cylinder, 10 cm tall
    cylinder = grasp_candidates(pose, size, ShapeClass.CYLINDER, config)
    top = cylinder.kind == GraspKind.TOP
    # Top-down the fingers close across the diameter: one position, the hand turned both ways,
    # along body x and y turned by 0 .. top_turns - 1 parts of a quarter turn: closing
    # directions every 90 / top_turns degrees, whatever yaw recognition gave the cylinder.
    n_top = 4 * config.top_turns
    assert top.sum() == n_top
    np.testing.assert_allclose(cylinder.tcp[top, :2], np.tile(pose[:2, 3], (n_top, 1)),
                               atol=1e-12)
    closing = cylinder.hand[top, :3, 1]
    np.testing.assert_allclose(closing[:, 2], 0.0, atol=1e-12)
    angles = np.sort(np.round(np.degrees(np.arctan2(closing[:, 1], closing[:, 0])) - np.degrees(
        0.7), 6) % 360.0)
    np.testing.assert_allclose(angles, np.arange(n_top) * 360.0 / n_top, atol=1e-6)
    assert (grasp_candidates(pose, size, ShapeClass.CYLINDER, replace(config, top_turns=1)).kind
            == GraspKind.TOP).sum() == 4  # body x or y only
    box = grasp_candidates(pose, size, ShapeClass.BOX, config)
    assert (box.kind == GraspKind.TOP).sum() == 12  # a square section: 3 positions on each face
    # Side grasps closing along the axis (on the flat ends) still slide along the section.
    side = ~top & np.isclose(cylinder.opening, 0.1)
    assert not side.any()  # 10 cm does not fit the hand
    # Side-on the contacts slide along the axis, as on the square box's faces.
    assert (~top).sum() == (box.kind == GraspKind.SIDE).sum() == 24


def test_the_candidates_of_k_scenes_are_those_of_each_scene() -> None:
    """scene_grasp_candidates (the grasp checks' batch) gives each pose what grasp_candidates
    gives it alone, in the same order; poses with different up axes are refused."""
    config, rng = GraspConfig(), np.random.default_rng(7)
    size = np.array([0.025, 0.03, 0.045])
    poses = se2_pose(rng.uniform(0.3, 0.6, 5), rng.uniform(-0.2, 0.2, 5),
                     rng.uniform(-np.pi, np.pi, 5))
    poses[:, 2, 3] = TABLE_Z + size[2]
    for shape in (ShapeClass.BOX, ShapeClass.CYLINDER):
        batch = scene_grasp_candidates(poses, size, shape, config)
        assert batch.hand.shape == (5, len(batch), 4, 4)
        for k in range(5):
            alone = grasp_candidates(poses[k], size, shape, config)
            np.testing.assert_array_equal(batch.hand[k], alone.hand)
            np.testing.assert_array_equal(batch.tcp[k], alone.tcp)
            np.testing.assert_array_equal(batch.opening, alone.opening)
            assert list(batch.kind) == list(alone.kind)
    lying = poses.copy()
    lying[1, :3, :3] = lying[1, :3, :3] @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    with pytest.raises(ValueError, match="one up axis"):
        scene_grasp_candidates(lying, size, ShapeClass.BOX, config)


def test_an_executable_grasp_also_reaches_its_approach_point(planner: GraspPlanner) -> None:
    """At the far edge of the reach the grasp pose has IK, the executed grasp's first via
    point 30 cm above it has not: the cost may count it, a task is not done on it."""
    far = boxes([(0.65, 0.2)], [(0.02, 0.02, 0.02)])  # in the workspace, its far corner
    (grasp,) = planner.best_grasps(scene_of(far), 0)
    assert grasp is not None and grasp.kind is GraspKind.TOP
    assert planner.best_grasps(scene_of(far), 0, executable=True) == [None]
    task = Task(TaskKind.GRASP_CLUTTER, target=0)
    assert not task_done(task, far.poses, scene_of(far), CELL, planner)
    near = boxes([(0.55, 0.0)], [(0.02, 0.02, 0.02)])
    assert task_done(task, near.poses, scene_of(near), CELL, planner)


def test_an_executable_grasp_is_one_the_executor_plans(planner: GraspPlanner) -> None:
    """Close to the robot's base the grasp pose and the point above it have IK but the
    descent, planned from the executor's home as push_executor plans it, has none for some
    grasps: exactly the grasps whose motion plans and passes the envelope are executable."""
    scene = scene_of(boxes([(0.30, 0.20)], [(0.02, 0.02, 0.02)]))
    valid = planner.valid_grasps(scene, 0, limit=60)
    executable = planner.valid_grasps(scene, 0, executable=True, limit=60)
    motion = MotionPlanner(MotionConfig(arm_id="panda"))  # push_executor's, on its defaults
    envelope = SafetyEnvelope(SafetyConfig(arm_id="panda", cell=CELL))

    def executed(hand: np.ndarray) -> bool:  # as push_executor receives and plans it
        plan = motion.grasp(received_pose(*pose_to_pos_quat(hand)),
                            np.array(DEFAULT_CAPTURE_JOINTS), 0.10, 0.10)
        return (not isinstance(plan, PlanFailure) and envelope.check(plan.reach) is None
                and envelope.check(plan.lift) is None)

    kept = {tuple(np.round(c.hand, 9).ravel()) for c in executable}
    assert 0 < len(executable) < len(valid) == 12
    for c in valid:
        assert executed(c.hand) == (tuple(np.round(c.hand, 9).ravel()) in kept)


def test_valid_grasps_lists_distinct_grasps_best_first(planner: GraspPlanner) -> None:
    """The grasps tried in turn after a refused one: the first is best_grasps' choice, each
    has IK at its own pose, all are different hand poses, and a 4 cm box offers more than
    one."""
    small = boxes([(0.45, 0.05)], [(0.02, 0.02, 0.02)], yaws=[0.4])
    choices = planner.valid_grasps(scene_of(small), 0, executable=True, limit=4)
    assert len(choices) == 4
    (best,) = planner.best_grasps(scene_of(small), 0, executable=True)
    assert best is not None
    np.testing.assert_array_equal(choices[0].hand, best.hand)
    for c in choices:
        np.testing.assert_allclose(planner.arm.hand_pose(c.q)[:3, 3], c.hand[:3, 3], atol=2e-3)
    assert len({tuple(np.round(c.hand, 6).ravel()) for c in choices}) == 4
    assert len(planner.valid_grasps(scene_of(small), 0, limit=1)) == 1
    with pytest.raises(ValueError, match="limit must be >= 1"):
        planner.valid_grasps(scene_of(small), 0, limit=0)
    with pytest.raises(ValueError, match="one scene"):
        planner.valid_grasps(scene_of(small, k=2), 0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1.5, 1.5), min_size=7, max_size=7))
def test_no_joints_put_the_wrist_above_its_bound(planner: GraspPlanner,
                                                offset: list[float]) -> None:
    """highest_wrist (from the hand pose alone) is never below the wrist centre that joints
    reaching that hand pose give, and is reached (the wrist on top of its circle)."""
    q = np.array(DEFAULT_CAPTURE_JOINTS) + np.array(offset)
    wrist = planner.arm.frame_pose("panda_link6", q)[2, 3]
    assert planner.highest_wrist(planner.arm.hand_pose(q)[None])[0] >= wrist - 1e-9


def test_the_wrist_bound_is_tight(planner: GraspPlanner) -> None:
    rng = np.random.default_rng(0)
    gaps = []
    for _ in range(300):
        q = np.array(DEFAULT_CAPTURE_JOINTS) + rng.uniform(-1.5, 1.5, 7)
        gaps.append(planner.highest_wrist(planner.arm.hand_pose(q)[None])[0]
                    - planner.arm.frame_pose("panda_link6", q)[2, 3])
    assert min(gaps) >= -1e-9 and min(gaps) < 1e-3 and max(gaps) <= 2 * 0.088 + 1e-9


def test_the_cost_check_refuses_side_grasps_the_wrist_rule_refuses() -> None:
    """A side grasp of a low box passes the gripper boxes and has IK, and the executor's
    envelope refuses it (wrist centre below 13 cm): with cost_wrist_rule the cost's check
    refuses it as well, and keeps the one the executor carries out."""
    side = GraspPlanner(GraspConfig(kinds=(GraspKind.SIDE,), cost_wrist_rule=True))
    low = boxes([(0.45, 0.05)], [(0.02, 0.03, 0.04)])  # 8 cm tall
    assert side.valid_grasps(scene_of(low), 0, executable=True, limit=60) == []

    def low_wrist(planner: GraspPlanner) -> list[GraspChoice]:
        return [c for c in planner.valid_grasps(scene_of(low), 0, limit=60)
                if planner.arm.frame_pose("panda_link6", c.q)[2, 3] - TABLE_Z < 0.13]

    assert low_wrist(side) == []
    assert len(low_wrist(GraspPlanner(GraspConfig(kinds=(GraspKind.SIDE,))))) >= 4
    tall = boxes([(0.45, 0.05)], [(0.015, 0.03, 0.06)])  # 12 cm tall
    executable = side.valid_grasps(scene_of(tall), 0, executable=True, limit=60)
    assert len(executable) == 1 and len(side.valid_grasps(scene_of(tall), 0, limit=60)) >= 1


def test_checking_in_rounds_gives_the_grasps_of_checking_all_at_once() -> None:
    """check_chunk only changes how many candidates a round checks: 1 and more than a
    scene has give the same grasps, for one and for many scenes (a 4 cm box among
    neighbours moved by up to 4 cm)."""
    rng = np.random.default_rng(3)
    objects = boxes([(0.45, 0.05), (0.45, 0.17), (0.57, 0.02)],
                    [(0.02, 0.02, 0.02), (0.03, 0.03, 0.05), (0.02, 0.04, 0.03)])
    scenes = np.broadcast_to(objects.poses, (12, 3, 4, 4)).copy()
    scenes[:, 1:, :2, 3] += rng.uniform(-0.04, 0.04, (12, 2, 2))
    many = Scene(scenes, objects.sizes, objects.e1, objects.e2, objects.table_z)
    one = GraspPlanner(GraspConfig(check_chunk=1))
    whole = GraspPlanner(GraspConfig(check_chunk=1000))
    costs = one.terminal_cost(many, 0)
    np.testing.assert_array_equal(costs, whole.terminal_cost(many, 0))
    assert 0 < costs.sum() < len(costs)  # some scenes graspable, some not
    for k in range(3):
        scene = Scene(scenes[k:k + 1], objects.sizes, objects.e1, objects.e2, objects.table_z)
        a = one.valid_grasps(scene, 0, limit=20)
        b = whole.valid_grasps(scene, 0, limit=20)
        assert [c.hand.tolist() for c in a] == [c.hand.tolist() for c in b]


def test_a_4cm_box_has_a_feasible_top_grasp_by_ik(planner: GraspPlanner) -> None:
    small = boxes([(0.45, 0.05)], [(0.02, 0.02, 0.02)], yaws=[0.4])
    (choice,) = planner.best_grasps(scene_of(small), 0)
    assert choice is not None and choice.kind is GraspKind.TOP
    assert choice.opening == pytest.approx(0.04)
    arm = planner.arm
    assert arm.within_limits(choice.q)
    np.testing.assert_allclose(arm.hand_pose(choice.q), choice.hand, atol=2e-3)
    tcp = choice.hand @ np.array([0, 0, planner.config.collision.gripper.tcp_offset, 1.0])
    assert tcp[2] == pytest.approx(TABLE_Z + 0.04 - planner.config.grasp_depth)
    # The same box hemmed in by two tall boxes on its sides cannot be grasped.
    hemmed = boxes([(0.45, 0.05), (0.45, 0.11), (0.45, -0.01)],
                   [(0.02, 0.02, 0.02), (0.06, 0.035, 0.06), (0.06, 0.035, 0.06)], [0.0] * 3)
    assert planner.terminal_cost(scene_of(hemmed), 0)[0] == 1.0


def test_the_neighbour_margin_keeps_room_to_the_neighbours_only() -> None:
    """A 4 cm box between two tall boxes at +- d along y: top grasps exist from some d on, and
    with ``neighbour_margin`` 1 cm from 1 cm farther (the scan's 2 mm steps). A lone target
    keeps every grasp with a 2 cm neighbour margin: the target itself is not grown (grown by
    2 cm it would not fit the 7 cm opening)."""

    def nearest_graspable(margin: float) -> float:
        planner = GraspPlanner(GraspConfig(kinds=(GraspKind.TOP,), neighbour_margin=margin))
        for d in np.arange(0.10, 0.20, 0.002):
            hemmed = boxes([(0.45, 0.05), (0.45, 0.05 + d), (0.45, 0.05 - d)],
                           [(0.02, 0.02, 0.02), (0.06, 0.035, 0.06), (0.06, 0.035, 0.06)])
            if planner.best_grasps(scene_of(hemmed), 0)[0] is not None:
                return float(d)
        raise AssertionError(f"no grasp up to d = 0.2 m with neighbour_margin {margin}")

    assert nearest_graspable(0.01) - nearest_graspable(0.0) == pytest.approx(0.01, abs=2.1e-3)
    lone = scene_of(boxes([(0.45, 0.05)], [(0.02, 0.02, 0.02)], yaws=[0.4]))
    hands = [[c.hand for c in GraspPlanner(GraspConfig(neighbour_margin=m)).valid_grasps(
        lone, 0, limit=60)] for m in (0.0, 0.02)]
    assert len(hands[0]) > 0
    np.testing.assert_array_equal(hands[0], hands[1])
    with pytest.raises(ValueError, match="neighbour_margin"):
        GraspConfig(neighbour_margin=-0.001)


@pytest.mark.parametrize("arm_id", ["panda", "fr3"])
def test_ik_recovers_reachable_hand_poses_within_the_joint_limits(arm_id: str) -> None:
    arm, rng = arm_model(arm_id), np.random.default_rng(3)
    lower, upper = np.array(arm.limits.lower), np.array(arm.limits.upper)
    targets = np.array([arm.hand_pose(rng.uniform(lower, upper)) for _ in range(20)])
    result = solve_hand_ik_seeded(arm, targets, IKConfig())
    assert all(arm.within_limits(q) for q in result.q)
    assert result.success.sum() >= 17
    reached = arm.hand_poses(result.q[result.success])
    np.testing.assert_allclose(reached[:, :3, 3], targets[result.success, :3, 3], atol=1e-3)
    far = np.eye(4)
    far[:3, 3] = (1.5, 0.0, 0.3)  # beyond the arm's reach
    assert not solve_hand_ik_seeded(arm, far[None], IKConfig()).success[0]


@pytest.mark.parametrize("arm_id", ["panda", "fr3"])
def test_ik_gives_up_a_seed_that_stalls_and_keeps_the_solutions(arm_id: str) -> None:
    """The stall rule of the grasp checks (GRASP_IK): a target out of reach costs a fraction of
    the 3 x 150 steps, and reachable targets stay solved (module docstring of ik: 189 of 190
    on 200 random configurations, panda)."""
    arm, rng = arm_model(arm_id), np.random.default_rng(5)
    far = np.eye(4)
    far[:3, 3] = (1.5, 0.0, 0.3)
    plain = solve_hand_ik_seeded(arm, far[None], IKConfig())
    stalled = solve_hand_ik_seeded(arm, far[None], GRASP_IK)
    assert not plain.success[0] and not stalled.success[0]
    assert plain.iterations[0] == 3 * IKConfig().max_iterations
    assert stalled.iterations[0] < plain.iterations[0] / 2
    lower, upper = np.array(arm.limits.lower), np.array(arm.limits.upper)
    targets = np.array([arm.hand_pose(rng.uniform(lower, upper)) for _ in range(30)])
    solved = {name: solve_hand_ik_seeded(arm, targets, config).success
              for name, config in (("plain", IKConfig()), ("stall", GRASP_IK))}
    assert solved["plain"].sum() >= 25
    assert (solved["plain"] & ~solved["stall"]).sum() <= 1
    with pytest.raises(ValueError, match="stall_iterations"):
        IKConfig(stall_iterations=-1)
    with pytest.raises(ValueError, match="stall_gain"):
        IKConfig(stall_gain=1.0)


# --- costs -----------------------------------------------------------------------------------


def poses_at(xy: np.ndarray) -> np.ndarray:
    """(K, 1, N, 4, 4) poses at table height with centres ``xy`` (K, N, 2)."""
    poses = se2_pose(xy[..., 0], xy[..., 1], np.zeros(xy.shape[:-1]))
    poses[..., 2, 3] = TABLE_Z + 0.02
    return poses[:, None]


def test_costs_have_their_hand_computed_values() -> None:
    xy = np.array([[[0.40, 0.00], [0.50, 0.10]]])
    labelled = Task(TaskKind.MOVING, goals=((0.50, 0.10), (0.40, 0.04)), labelled=True)
    unlabelled = Task(TaskKind.MOVING, goals=((0.50, 0.10), (0.40, 0.04)))
    # Labelled: ((0.1^2 + 0.1^2) + (0.1^2 + 0.06^2)) / 2; assigned: (0.04^2 + 0) / 2.
    assert moving_cost(poses_at(xy), labelled)[0] == pytest.approx(0.0168)
    assert moving_cost(poses_at(xy), unlabelled)[0] == pytest.approx(0.0008)
    three = np.array([[[0.30, 0.0], [0.40, 0.0], [0.60, 0.0]]])
    assert singulation_cost(poses_at(three), 0.2)[0] == pytest.approx(0.1 + 0.0 + 0.0)
    assert singulation_cost(poses_at(three), 0.05)[0] == 0.0
    objects = boxes([(0.4, 0.0)], [(0.02, 0.02, 0.02)])
    gone = np.array([[[CELL.workspace_bounds[0][1] + 0.01, 0.0], [0.4, 0.0]]])
    for task in (unlabelled, Task(TaskKind.SINGULATION),
                 Task(TaskKind.INTERACTIVE_MOVING, goals=((0.3, 0.0),), target=1)):
        two = boxes([(0.4, 0.0), (0.5, 0.0)], [(0.02, 0.02, 0.02)] * 2)
        assert task_cost(task, poses_at(gone), scene_of(two), CELL)[0] == np.inf
    interactive = Task(TaskKind.INTERACTIVE_MOVING, goals=((0.3, 0.0),), target=0)
    assert task_cost(interactive, poses_at(np.array([[[0.4, 0.05]]])), scene_of(objects),
                     CELL)[0] == pytest.approx(0.0125)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0.2, 0.6), st.floats(-0.2, 0.2)), min_size=1, max_size=4),
       st.permutations(range(4)), st.integers(0, 2**31))
def test_the_unlabelled_moving_cost_ignores_the_goals_order(
        goals: list[tuple[float, float]], order: list[int], seed: int) -> None:
    rng = np.random.default_rng(seed)
    xy = rng.uniform([0.2, -0.2], [0.6, 0.2], (3, len(goals), 2))
    shuffled = [goals[i] for i in order if i < len(goals)]
    a = moving_cost(poses_at(xy), Task(TaskKind.MOVING, goals=tuple(goals)))
    b = moving_cost(poses_at(xy), Task(TaskKind.MOVING, goals=tuple(shuffled)))
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    # The optimum is no worse than the identity labelling.
    rows, cols = goal_assignment(xy[0], np.array(goals))
    identity = np.mean(np.sum((xy[0] - np.array(goals)) ** 2, axis=-1))
    assert a[0] <= identity + 1e-15
    assert len(rows) == len(cols) == len(goals)


def test_task_done_judges_the_observed_state(planner: GraspPlanner) -> None:
    objects = boxes([(0.45, 0.0)], [(0.02, 0.02, 0.02)])
    moving = Task(TaskKind.MOVING, goals=((0.55, 0.0),))
    at = objects.poses.copy()
    at[0, 0, 3] = 0.53
    assert task_done(moving, at, scene_of(objects), CELL)
    assert not task_done(moving, objects.poses, scene_of(objects), CELL)  # right y, wrong x
    off = at.copy()
    off[0, :3, 3] = (0.55, 0.0, TABLE_Z - 0.2)  # at the goal's xy but fallen off the table
    assert not task_done(moving, off, scene_of(objects), CELL)
    pair = boxes([(0.40, 0.0), (0.61, 0.0)], [(0.02, 0.02, 0.02)] * 2)
    assert task_done(Task(TaskKind.SINGULATION), pair.poses, scene_of(pair), CELL)
    close = boxes([(0.40, 0.0), (0.59, 0.0)], [(0.02, 0.02, 0.02)] * 2)
    assert not task_done(Task(TaskKind.SINGULATION), close.poses, scene_of(close), CELL)
    grasp = Task(TaskKind.GRASP_CLUTTER, target=0)
    assert task_done(grasp, objects.poses, scene_of(objects), CELL, planner)


# --- MPC with the shipped SQPD-Net -----------------------------------------------------------


def test_mpc_moves_a_box_towards_its_goal(sqpdnet: DynamicsModel) -> None:
    objects = boxes([(0.40, 0.0)], [(0.03, 0.03, 0.03)])
    task = Task(TaskKind.MOVING, goals=((0.50, 0.0),))
    result = plan_push(sqpdnet, objects, np.zeros(1, dtype=np.int64), task, MPCConfig(),
                       np.random.default_rng(0))
    assert result is not None
    still = moving_cost(objects.poses[None, None], task)[0]  # no motion: 0.01 m^2
    assert result.cost < 0.2 * still
    assert math.cos(result.yaw) > 0.9  # it pushes towards +x
    np.testing.assert_allclose(result.predicted[-1, 0, :2, 3], (0.5, 0.0), atol=0.03)
    assert result.num_candidates == 64 and len(result.costs) <= 64


def test_mpc_singulates_two_touching_boxes(sqpdnet: DynamicsModel) -> None:
    objects = boxes([(0.40, 0.0), (0.46, 0.0)], [(0.03, 0.03, 0.03)] * 2)
    task = Task(TaskKind.SINGULATION)
    result = plan_push(sqpdnet, objects, np.zeros(2, dtype=np.int64), task, MPCConfig(),
                       np.random.default_rng(1))
    assert result is not None
    before = singulation_cost(objects.poses[None, None], task.tau)[0]
    # A clear separation: the predicted gap between the centres grows by at least 3 cm (the
    # shipped model predicts 10.9 cm for the chosen push, from 6 cm).
    assert result.cost < before - 0.03
    gap = np.linalg.norm(np.diff(result.predicted[-1, :, :2, 3], axis=0))
    assert gap > 0.06 + 0.03
    # Pushes starting between the touching boxes come down on the other box: rejected.
    assert 0 < result.num_rejected < result.num_candidates


def test_mpc_interactive_moving_never_pushes_the_target(sqpdnet: DynamicsModel) -> None:
    objects = boxes([(0.45, 0.0), (0.52, 0.0)], [(0.025, 0.025, 0.03), (0.03, 0.03, 0.03)])
    task = Task(TaskKind.INTERACTIVE_MOVING, goals=((0.35, 0.0),), target=0)
    result = plan_push(sqpdnet, objects, np.zeros(2, dtype=np.int64), task, MPCConfig(),
                       np.random.default_rng(2))
    assert result is not None
    assert np.all(result.actions[:, :, 0] == 1)
    still = task_cost(task, objects.poses[None, None], scene_of(objects), CELL)[0]
    assert result.cost < still
    assert math.cos(result.yaw) < -0.9  # push the other box into the target, towards -x


def test_mpc_grasping_in_clutter_clears_the_target(sqpdnet: DynamicsModel,
                                                   planner: GraspPlanner) -> None:
    # A 4 cm cube with a tall box touching its +y side: no top grasp fits; the box must go.
    objects = boxes([(0.45, 0.0), (0.45, 0.062)], [(0.02, 0.02, 0.02), (0.04, 0.04, 0.06)])
    task = Task(TaskKind.GRASP_CLUTTER, target=0)
    shapes = np.zeros(2, dtype=np.int64)
    assert not task_done(task, objects.poses, scene_of(objects), CELL, planner)
    result = plan_push(sqpdnet, objects, shapes, task, MPCConfig(num_sequences=60),
                       np.random.default_rng(4), planner)
    assert result is not None
    assert result.cost <= 3 * task.grasp_step_penalty
    assert result.predicted.shape == (3, 2, 4, 4)
    grasped = min(i for i in range(3) if planner.terminal_cost(
        Scene(result.predicted[i][None], objects.sizes, objects.e1, objects.e2, TABLE_Z),
        0)[0] == 0.0)
    assert result.cost == pytest.approx(task.grasp_step_penalty * (grasped + 1))


def test_mpc_is_reproducible_for_a_seed(sqpdnet: DynamicsModel) -> None:
    objects = boxes([(0.40, 0.0), (0.46, 0.02)], [(0.03, 0.03, 0.03)] * 2)
    task = Task(TaskKind.MOVING, goals=((0.5, 0.1), (0.3, -0.1)))
    config = MPCConfig(num_sequences=20, horizon=2)
    a = plan_push(sqpdnet, objects, np.zeros(2, dtype=np.int64), task, config,
                  np.random.default_rng(7))
    b = plan_push(sqpdnet, objects, np.zeros(2, dtype=np.int64), task, config,
                  np.random.default_rng(7))
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.costs, b.costs)
    assert a.predicted.shape == (2, 2, 4, 4)
    assert np.isfinite(a.cost)


def test_mpc_pushes_a_slender_box_high_only_where_it_does_not_tip() -> None:
    """tip_ratio in every push of a sequence (first and later ones): a standing 2 x 10 x 13 cm
    box is pushed at 4.8 cm only along its 10 cm axis (5 cm ahead of the centre), never along
    its 2 cm one or the diagonals (1 and 4.2 cm ahead); without the ratio it is."""
    objects = boxes([(0.42, 0.0)], [(0.01, 0.05, 0.065)])
    task = Task(TaskKind.MOVING, goals=((0.5, 0.1),))
    static = create_backend("static")
    for ratio in (1.0, None):
        config = MPCConfig(num_sequences=200, horizon=3,
                           sampler=PushSamplerConfig(num_heights=2, tip_ratio=ratio))
        result = plan_push(static, objects, np.zeros(1, dtype=np.int64), task, config,
                           np.random.default_rng(3))
        assert result is not None
        yaw, height = result.actions[..., 1], result.actions[..., 2]
        high = height > 1e-9
        along_y = np.isclose(np.abs(np.sin(yaw)), 1.0)
        assert high[:, 0].any() and high[:, 1:].any()
        if ratio is None:
            assert (high & ~along_y).any()
        else:
            assert not (high & ~along_y).any()


def test_slender_objects_are_judged_on_their_vertical_axis() -> None:
    """A 14 cm tall cylinder-like column (r 2.4 cm) and a 19 x 15 x 2.4 cm box standing on its
    long edge (body z along base y) are slender; a 7 cm cube and the column lying down are not."""
    objects = boxes([(0.35, 0.0), (0.45, 0.0), (0.40, 0.1), (0.40, -0.1)],
                    [(0.024, 0.024, 0.07), (0.035, 0.035, 0.035), (0.024, 0.024, 0.07),
                     (0.012, 0.075, 0.095)])
    on_side = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    objects.poses[2, :3, :3] = on_side  # lying: body z along base -y
    objects.poses[3, :3, :3] = on_side  # standing on edge: 15 cm tall (body y up), 2.4 cm thick
    np.testing.assert_array_equal(slender_objects(objects, 3.0), [True, False, False, True])


def test_mpc_does_not_knock_a_slender_object_over(sqpdnet: DynamicsModel) -> None:
    """A cube whose goal lies beyond a 14 cm tall column right in front of it: without the
    knock-over rule the best push drives the cube into the column (predicted to move it), with
    it no chosen push is predicted to move the column by more than contact_motion."""
    objects = boxes([(0.40, 0.0), (0.465, 0.0)], [(0.03, 0.03, 0.03), (0.024, 0.024, 0.07)])
    task = Task(TaskKind.MOVING, goals=((0.52, 0.0), (0.465, 0.0)), labelled=True)
    shapes = np.zeros(2, dtype=np.int64)
    moved = {}
    for ratio in (None, 3.0):
        result = plan_push(sqpdnet, objects, shapes, task, MPCConfig(slender_ratio=ratio),
                           np.random.default_rng(0))
        assert result is not None and np.isfinite(result.cost)
        moved[ratio] = np.linalg.norm(result.predicted[0, 1, :2, 3] - objects.poses[1, :2, 3])
        knocked = ~np.isfinite(result.costs)
        if ratio is not None:
            assert knocked.any()
    assert moved[None] > 0.01 >= moved[3.0]


def test_a_stuck_step_is_planned_again_with_longer_sequences(sqpdnet: DynamicsModel) -> None:
    """Interactive moving on eq. 16 alone (no staging term) with the target 10 cm from its goal
    and the only other cube 18 cm beside it: no single push reaches the target, so at horizon 1
    no push is predicted to bring it nearer (by the stuck rule's 5 %); the stuck rule plans
    again with longer sequences and returns one that is, never pushing the target."""
    objects = boxes([(0.40, 0.0), (0.40, 0.18)], [(0.03, 0.03, 0.03), (0.03, 0.03, 0.03)])
    task = Task(TaskKind.INTERACTIVE_MOVING, goals=((0.30, 0.0),), target=0, staging_weight=0)
    shapes = np.zeros(2, dtype=np.int64)
    enough = (1 - MPCConfig.stuck_gain) * 0.10 ** 2  # the cost now: 10 cm, squared
    off = plan_push(sqpdnet, objects, shapes, task, MPCConfig(stuck_horizon=0),
                    np.random.default_rng(0))
    on = plan_push(sqpdnet, objects, shapes, task, MPCConfig(stuck_horizon=3),
                   np.random.default_rng(0))
    assert off is not None and on is not None
    assert off.predicted.shape[0] == 1 and off.cost > enough
    assert on.predicted.shape[0] > 1 and on.cost < enough
    assert np.all(on.actions[:, :, 0] == 1)


def test_staging_gap_has_its_hand_computed_values() -> None:
    """Target cube (4 cm) at x = 0.45 with its goal at x = 0.30: an object pushes it there from
    x = 0.45 + 0.02 + its own half-width; a 4 cm cube at (0.49, 0.05) is 5 cm from that point, an
    upright cylinder of radius 3 cm at (0.50, 0) is on it; a lone target has no stager."""
    cubes = boxes([(0.45, 0.0), (0.49, 0.05), (0.30, 0.20)], [(0.02, 0.02, 0.02)] * 3)
    goal = np.array([0.30, 0.0])
    assert staging_gap(cubes.poses[None], scene_of(cubes), 0, goal)[0] == pytest.approx(0.05)
    cylinder = Scene(boxes([(0.45, 0.0), (0.50, 0.0)], [(0.02, 0.02, 0.02)] * 2).poses[None],
                     np.array([[0.02] * 3, [0.03, 0.03, 0.02]]), np.full(2, 0.2),
                     np.array([0.2, 1.0]), TABLE_Z)
    assert staging_gap(cylinder.poses, cylinder, 0, goal)[0] == pytest.approx(0.0, abs=1e-12)
    lone = boxes([(0.45, 0.0)], [(0.02, 0.02, 0.02)])
    assert staging_gap(lone.poses[None], scene_of(lone), 0, goal)[0] == np.inf
    task = Task(TaskKind.INTERACTIVE_MOVING, goals=((0.30, 0.0),), target=0)
    assert task_cost(task, cubes.poses[None, None], scene_of(cubes), CELL)[0] == pytest.approx(
        0.15 ** 2 + task.staging_weight * 0.05 ** 2)


def test_a_push_that_cannot_reach_the_target_stages_an_object_behind_it(
        sqpdnet: DynamicsModel) -> None:
    """The scene of the stuck-rule test with the staging term: at horizon 1 the best push
    brings the other cube nearer the point behind the target, never pushing the target."""
    objects = boxes([(0.40, 0.0), (0.40, 0.18)], [(0.03, 0.03, 0.03), (0.03, 0.03, 0.03)])
    task = Task(TaskKind.INTERACTIVE_MOVING, goals=((0.30, 0.0),), target=0)
    goal = task.goal_array[0]
    result = plan_push(sqpdnet, objects, np.zeros(2, dtype=np.int64), task,
                       MPCConfig(stuck_horizon=0), np.random.default_rng(0))
    assert result is not None and np.all(result.actions[:, :, 0] == 1)
    before = staging_gap(objects.poses[None], scene_of(objects), 0, goal)[0]
    after = staging_gap(result.predicted[-1][None], scene_of(objects), 0, goal)[0]
    assert after < before - 0.03, (before, after)


def test_edge_advance_counts_only_the_way_into_the_margin_band() -> None:
    """Workspace x in [0.149, 0.661]: with a 3 cm margin the band starts at x = 0.631. From
    0.60 to 0.65 a centre goes 1.9 cm into it; from 0.64 (already 0.9 cm in) to 0.65, 1 cm
    further; back inwards, or along the band, 0."""
    (_, x1), (y0, _), _ = CELL.workspace_bounds
    start = poses_at(np.array([[[0.60, 0.0], [0.64, 0.0], [0.64, y0 + 0.01]]]))[0, 0]
    after = poses_at(np.array([[[0.65, 0.0], [0.65, 0.0], [0.60, y0 + 0.01]]]))
    got = edge_advance(after, start, CELL, 0.03)[0, 0]
    np.testing.assert_allclose(got, [0.65 - (x1 - 0.03), 0.01, 0.0], atol=1e-12)
    assert EDGE_TOLERANCE < 0.01
    scene = scene_of(boxes([(0.6, 0.0), (0.64, 0.0), (0.64, y0 + 0.01)], [(0.02,) * 3] * 3))
    task = Task(TaskKind.SINGULATION)
    assert task_cost(task, after, scene, CELL)[0] < np.inf
    assert task_cost(task, after, scene, CELL, start=start, edge_margin=0.03)[0] == np.inf
    with pytest.raises(ValueError, match="start poses"):
        task_cost(task, after, scene, CELL, edge_margin=0.03)


def test_mpc_keeps_a_box_off_the_table_edge(sqpdnet: DynamicsModel) -> None:
    """A box 4 cm from the +x end of the workspace (the table ends 6 mm further in), its goal on
    the boundary: without the margin the best push takes its centre into the 3 cm band, with it
    the predicted centre stays out of the band (within the tolerance)."""
    (_, x1), _, _ = CELL.workspace_bounds
    objects = boxes([(x1 - 0.07, 0.0)], [(0.02, 0.02, 0.02)])
    task = Task(TaskKind.MOVING, goals=((x1, 0.0),))
    shapes = np.zeros(1, dtype=np.int64)
    reach = {}
    for margin in (0.0, 0.03):
        result = plan_push(sqpdnet, objects, shapes, task, MPCConfig(edge_margin=margin),
                           np.random.default_rng(0))
        assert result is not None and np.isfinite(result.cost)
        reach[margin] = result.predicted[0, 0, 0, 3]
    assert reach[0.0] > x1 - 0.03 + EDGE_TOLERANCE
    assert reach[0.03] <= x1 - 0.03 + EDGE_TOLERANCE


def test_a_top_grasp_may_put_the_hand_above_the_workspace_box() -> None:
    """A 4 x 4 x 16 cm standing box: its top grasp has the tool tip 2 cm below the top (z =
    0.383 m, inside the workspace box) and the hand origin 10.34 cm above (0.486 m, over the
    box top at 0.435 m). The grasp is valid, and the executor's goal check takes it; with a
    workspace 12 cm high the tool tip is outside and only side grasps remain."""
    objects = boxes([(0.45, 0.0)], [(0.02, 0.02, 0.08)])
    scene = scene_of(objects)
    choice = GraspPlanner(GraspConfig(kinds=(GraspKind.TOP,))).best_grasps(scene, 0)[0]
    assert choice is not None and choice.hand[2, 3] > CELL.workspace_bounds[2][1]
    position, quaternion = pose_to_pos_quat(choice.hand)
    assert SafetyEnvelope(SafetyConfig()).grasp_goal_error(
        position, quaternion, 0.05, 20.0, 0.0, 0.0) == ""
    low = CellGeometry(workspace_height=0.12)
    assert GraspPlanner(GraspConfig(kinds=(GraspKind.TOP,), cell=low)).best_grasps(
        scene, 0) == [None]
    side = GraspPlanner(GraspConfig(cell=low)).best_grasps(scene, 0)[0]
    assert side is not None and side.kind is GraspKind.SIDE
    assert "tool tip z" in SafetyEnvelope(SafetyConfig(cell=low)).grasp_goal_error(
        position, quaternion, 0.05, 20.0, 0.0, 0.0)


def test_mpc_samples_no_push_starting_outside_the_workspace() -> None:
    """A 4 cm box 4 cm from the +x end of the workspace: 3 of the 4 standoffs of the push
    towards -x (and some diagonals) start beyond x = 0.661 m, which the executor refuses; the
    MPC leaves them out of its candidates (horizon 1: every valid candidate once)."""
    (x0, x1), (y0, y1), (z0, z1) = CELL.workspace_bounds
    objects = boxes([(x1 - 0.04, 0.0)], [(0.02, 0.02, 0.02)])
    shapes = np.zeros(1, dtype=np.int64)
    cands = push_candidates(objects.poses, objects.sizes, shapes, TABLE_Z, PushSamplerConfig())
    inside = (cands.start[:, 0] <= x1) & (cands.start[:, 0] >= x0)
    assert 0 < inside.sum() < len(cands)
    task = Task(TaskKind.MOVING, goals=((0.4, 0.0),))
    result = plan_push(create_backend("static"), objects, shapes, task, MPCConfig(),
                       np.random.default_rng(0))
    assert result is not None and len(result.actions) == inside.sum()
    starts = resolve_pushes(result.actions[:, 0], ActionFrame.OBJECT_RELATIVE,
                            np.broadcast_to(objects.poses, (len(result.actions), 1, 4, 4)),
                            TABLE_Z).start
    assert np.all((starts[:, 0] >= x0) & (starts[:, 0] <= x1))
    assert np.all((starts[:, 1] >= y0) & (starts[:, 1] <= y1))
