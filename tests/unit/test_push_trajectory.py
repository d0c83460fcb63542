"""Push and grasp trajectories (sqpd_core.planning.trajectory) and the vectorised kinematics
they use (FrankaArm.hand_poses / hand_jacobians, ik.solve_hand_ik_batch)."""

from __future__ import annotations

import math
import time

import numpy as np
import pinocchio as pin
import pytest

from sqpd_core.cell import DEFAULT_CAPTURE_JOINTS, CellGeometry
from sqpd_core.kinematics import ARM_IDS, FRANKA_LIMITS, arm_model
from sqpd_core.kinematics.ik import IKConfig, ik_seeds, solve_hand_ik_batch
from sqpd_core.planning.gripper import GripperModel, PushToolConfig, push_hand_poses
from sqpd_core.planning.safety import SafetyConfig, SafetyEnvelope
from sqpd_core.planning.trajectory import (
    PUSH_PHASES,
    ArmTrajectory,
    GraspMotion,
    MotionConfig,
    MotionPlanner,
    PlanFailure,
    hermite_position_range,
    hermite_sample,
    hermite_speed_peak,
)

CELL = CellGeometry()
CAPTURE = np.array(DEFAULT_CAPTURE_JOINTS)
TCP = GripperModel().tcp_offset


@pytest.fixture(scope="module")
def planner() -> MotionPlanner:
    return MotionPlanner(MotionConfig())


def _random_joints(arm_id: str, count: int, seed: int) -> np.ndarray:
    limits = FRANKA_LIMITS[arm_id]
    return np.random.default_rng(seed).uniform(limits.lower, limits.upper, size=(count, 7))


# --- vectorised kinematics ---------------------------------------------------------------------


@pytest.mark.parametrize("arm_id", ARM_IDS)
def test_vectorised_fk_and_jacobian_match_pinocchio(arm_id: str) -> None:
    """5000 random configurations (4096 + a partial block): poses equal pinocchio's FK and
    Jacobians its LOCAL_WORLD_ALIGNED frame Jacobian to 1e-12."""
    arm = arm_model(arm_id)
    q = _random_joints(arm_id, 5000, 0)
    poses, jacobians = arm.hand_jacobians(q)
    assert np.array_equal(poses, arm.hand_poses(q))
    data = arm.model.createData()
    frame = arm.model.getFrameId(arm.hand_frame)
    for i in range(0, 5000, 97):
        assert np.abs(poses[i] - arm.hand_pose(q[i])).max() < 1e-12
        reference = pin.computeFrameJacobian(arm.model, data, q[i], frame,
                                             pin.LOCAL_WORLD_ALIGNED)
        assert np.abs(jacobians[i] - reference).max() < 1e-12


def test_vectorised_fk_refuses_bad_joints() -> None:
    arm = arm_model("panda")
    with pytest.raises(ValueError, match="finite joint angles"):
        arm.hand_poses(np.full((2, 7), np.nan))
    with pytest.raises(ValueError, match="finite joint angles"):
        arm.hand_poses(np.zeros(7))


@pytest.mark.parametrize("arm_id", ARM_IDS)
def test_batch_ik_recovers_reachable_hand_poses(arm_id: str) -> None:
    """Hand poses of 300 random configurations, from the ready-pose seeds (first of three):
    measured 74 % (panda) solved from the first seed alone, every solution within tolerance
    and within the limits minus the margin."""
    arm = arm_model(arm_id)
    q = _random_joints(arm_id, 300, 1)
    targets = arm.hand_poses(q)
    seeds = np.stack([ik_seeds(arm, t)[0] for t in targets])
    result = solve_hand_ik_batch(arm, targets, seeds, IKConfig(), limit_margin=0.01)
    assert result.success.mean() > 0.6
    reached = arm.hand_poses(result.q[result.success])
    assert np.abs(reached[:, :3, 3] - targets[result.success, :3, 3]).max() <= 1e-3
    assert np.all(result.q >= np.array(arm.limits.lower) + 0.01 - 1e-12)
    assert np.all(result.q <= np.array(arm.limits.upper) - 0.01 + 1e-12)
    # Warm starts, away from the stretched-arm boundary (joint 4 bent, joint 2 moderate):
    # 2 cm up from a solution converges within 10 steps (measured: all for the panda).
    limits = arm.limits
    low, high = np.array(limits.lower) + 0.3, np.array(limits.upper) - 0.3
    low[[1, 3]], high[[1, 3]] = (-1.2, -2.4), (1.2, -1.2)
    q = np.random.default_rng(4).uniform(low, high, size=(300, 7))
    moved = arm.hand_poses(q)
    moved[:, :3, 3] += np.array([0.0, 0.0, 0.02])
    warm = solve_hand_ik_batch(arm, moved, q, IKConfig(), max_iterations=10)
    assert warm.success.mean() > 0.98
    with pytest.raises(ValueError, match="targets but"):
        solve_hand_ik_batch(arm, targets[:2], seeds[:3], IKConfig())
    # The stall rule, when set, stops rows that stopped converging (off by default).
    stalled = solve_hand_ik_batch(arm, targets, seeds, IKConfig(stall_iterations=30),
                                  limit_margin=0.01)
    failed = ~result.success
    assert np.all(result.iterations[failed] == IKConfig().max_iterations)
    assert stalled.iterations[failed].mean() < IKConfig().max_iterations / 2
    assert stalled.success.sum() >= result.success.sum() - 0.05 * len(targets)


# --- Hermite helpers ---------------------------------------------------------------------------


def test_hermite_peak_speed_and_range_are_exact() -> None:
    """On 200 random segments the analytic peak |velocity| and position range enclose a dense
    sampling of the cubic and are attained by it (to the sampling's resolution)."""
    rng = np.random.default_rng(2)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 2.0, 200))])
    q = rng.normal(size=(201, 7))
    v = rng.normal(size=(201, 7))
    peak = hermite_speed_peak(times, q, v)
    low, high = hermite_position_range(times, q, v)
    s = np.linspace(0.0, 1.0, 4001)
    for k in range(200):
        seg = np.full(len(s), k)
        pos = hermite_sample(times, q, v, seg, s)
        vel = np.gradient(pos, s * (times[k + 1] - times[k]), axis=0)
        assert np.all(pos.min(axis=0) >= low[k] - 1e-12)
        assert np.all(pos.max(axis=0) <= high[k] + 1e-12)
        assert np.allclose(pos.min(axis=0), low[k], atol=1e-6)
        assert np.allclose(pos.max(axis=0), high[k], atol=1e-6)
        assert np.allclose(np.abs(vel).max(axis=0), peak[k], rtol=2e-3, atol=1e-3)
    assert np.allclose(hermite_sample(times, q, v, np.arange(200), np.zeros(200)), q[:-1])
    assert np.allclose(hermite_sample(times, q, v, np.arange(200), np.ones(200)), q[1:])


# --- pushes ------------------------------------------------------------------------------------


def _segments_end_at_rest(trajectory: ArmTrajectory) -> bool:
    """Every phase ends at rest (zero velocity at its last point)."""
    ends = [i for i in range(len(trajectory.phases))
            if i + 1 == len(trajectory.phases) or trajectory.phases[i + 1] != trajectory.phases[i]]
    return bool(np.all(trajectory.velocities[ends] == 0.0))


def test_a_push_follows_the_paper_via_points(planner: MotionPlanner) -> None:
    start, yaw, distance = np.array([0.45, 0.05, CELL.table_z + 0.03]), 0.7, 0.1
    plan = planner.push(start, yaw, distance, CAPTURE, CAPTURE)
    assert isinstance(plan, ArmTrajectory)
    phases = [p for i, p in enumerate(plan.phases) if i == 0 or plan.phases[i - 1] != p]
    assert tuple(phases) == PUSH_PHASES
    assert [plan.phases.count(p) for p in PUSH_PHASES] == [1, 15, 10, 15, 1]
    assert np.all(np.diff(plan.times) > 0) and plan.times[0] > 0
    assert np.all(plan.velocities[-1] == 0.0) and _segments_end_at_rest(plan)
    assert np.array_equal(plan.positions[-1], CAPTURE) and np.array_equal(plan.start, CAPTURE)
    # The commanded tool tips are where the joints put the tool tip (IK tolerance 1 mm).
    hand = planner.arm.hand_poses(plan.positions)
    tips = hand[:, :3, 3] + TCP * hand[:, :3, 2]
    assert np.abs(tips - plan.tool_targets).max() < 1e-3
    # The push phase: 10 evenly spaced tool tips on the line from the start to distance along
    # yaw, at the executed primitive's tool pose (push_hand_poses), at 5 cm/s.
    tool_start = push_hand_poses(start[None], np.array([yaw]), PushToolConfig(),
                                 GripperModel())[0]
    tip0 = tool_start[:3, 3] + TCP * tool_start[:3, 2]
    direction = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    push = np.array([p == "push" for p in plan.phases])
    expected = tip0 + np.outer(np.arange(1, 11) / 10 * distance, direction)
    assert np.abs(plan.tool_targets[push] - expected).max() < 1e-12
    first = np.flatnonzero(push)[0]
    assert np.allclose(plan.tool_targets[first - 1], tip0)
    assert plan.times[np.flatnonzero(push)[-1]] - plan.times[first - 1] >= distance / 0.05 - 1e-9
    # Descent and retreat are vertical lines of 0.30 m.
    for name in ("descend", "retreat"):
        line = plan.tool_targets[[p == name for p in plan.phases]]
        assert np.abs(line[:, :2] - line[0, :2]).max() < 1e-12
    assert np.isclose(plan.tool_targets[0, 2] - tip0[2], 0.30)


def test_push_joint_speeds_stay_within_the_planned_share_of_the_limits(
        planner: MotionPlanner) -> None:
    """Exact peak speeds of the Hermite interpolant <= velocity_scale (0.5) x the limits, and
    the transits reach it (they are timed by it)."""
    plan = planner.push(np.array([0.35, -0.15, CELL.table_z]), -2.0, 0.1, CAPTURE, CAPTURE)
    assert isinstance(plan, ArmTrajectory)
    peak = hermite_speed_peak(*plan.knots()) / np.array(planner.arm.limits.velocity)
    assert peak.max() <= 0.5 + 1e-12
    assert math.isclose(peak[0].max(), 0.5, rel_tol=1e-9)  # the approach transit


def test_a_push_without_home_ends_after_the_retreat(planner: MotionPlanner) -> None:
    plan = planner.push(np.array([0.45, 0.0, CELL.table_z]), 0.0, 0.1, CAPTURE)
    assert isinstance(plan, ArmTrajectory)
    assert plan.phases[-1] == "retreat" and "return" not in plan.phases


@pytest.mark.parametrize(("start", "yaw", "distance", "q", "words"), [
    ((math.nan, 0.0, 0.3), 0.0, 0.1, CAPTURE, "must be finite"),
    ((0.4, 0.0, 0.3), math.nan, 0.1, CAPTURE, "must be finite"),
    ((0.4, 0.0, 0.3), 0.0, 0.0, CAPTURE, "distance must be > 0"),
    ((0.4, 0.0, 0.3), 0.0, -0.1, CAPTURE, "distance must be > 0"),
    ((0.4, 0.0, 0.3), 0.0, 0.1, np.full(7, 3.5), "not finite within the panda limits"),
])
def test_invalid_push_inputs_are_refused(planner: MotionPlanner, start: tuple[float, ...],
                                         yaw: float, distance: float, q: np.ndarray,
                                         words: str) -> None:
    plan = planner.push(np.array(start), yaw, distance, q, CAPTURE)
    assert isinstance(plan, PlanFailure) and plan.reason == "invalid_input"
    assert words in plan.message


def test_an_unreachable_push_names_the_phase(planner: MotionPlanner) -> None:
    plan = planner.push(np.array([1.5, 0.0, 0.3]), 0.0, 0.1, CAPTURE, CAPTURE)
    assert isinstance(plan, PlanFailure) and plan.reason == "ik_approach", plan
    assert "no IK solution for the approach pose" in plan.message


def test_batch_and_single_plans_agree_and_plan_time(planner: MotionPlanner) -> None:
    """The same pushes planned one by one and in one batch give the same trajectories. Plan
    time per push (this machine, shared): printed; measured about 10 ms one by one and 2 ms
    in a batch of 100."""
    rng = np.random.default_rng(3)
    (x0, x1), (y0, y1), (z0, z1) = CELL.workspace_bounds
    start = rng.uniform([x0, y0, z0], [x1, y1, z1], size=(100, 3))
    yaw = rng.uniform(-math.pi, math.pi, 100)
    distance = np.full(100, 0.1)
    t0 = time.perf_counter()
    batch = planner.push_batch(start, yaw, distance, CAPTURE, CAPTURE)
    t_batch = (time.perf_counter() - t0) / 100
    t0 = time.perf_counter()
    single = [planner.push(start[i], yaw[i], 0.1, CAPTURE, CAPTURE) for i in range(20)]
    t_single = (time.perf_counter() - t0) / 20
    print(f"plan time per push: {t_single * 1e3:.1f} ms alone, {t_batch * 1e3:.1f} ms in a "
          f"batch of 100")
    for a, b in zip(single, batch[:20], strict=True):
        assert type(a) is type(b)
        if isinstance(a, ArmTrajectory) and isinstance(b, ArmTrajectory):
            assert np.allclose(a.positions, b.positions, atol=1e-9)
            assert np.allclose(a.times, b.times, atol=1e-9)
    assert t_single < 0.5


# --- grasps and stop ---------------------------------------------------------------------------


def test_a_top_grasp_reaches_descends_and_lifts(planner: MotionPlanner) -> None:
    hand = np.eye(4)
    hand[:3, :3] = np.diag([1.0, -1.0, -1.0])  # hand z down
    hand[:3, 3] = (0.45, 0.05, CELL.table_z + 0.04 + TCP)
    motion = planner.grasp(hand, CAPTURE, 0.10, 0.10)
    assert isinstance(motion, GraspMotion)
    reach, lift = motion.reach, motion.lift
    assert set(reach.phases) == {"approach", "descend"} and set(lift.phases) == {"lift"}
    assert reach.phases[0] == "approach"
    for part in (reach, lift):
        assert np.all(np.diff(part.times) > 0) and part.times[0] > 0
        assert np.all(part.velocities[-1] == 0.0)
    assert np.array_equal(lift.start, reach.positions[-1])
    final = planner.arm.hand_pose(reach.positions[-1])
    assert np.linalg.norm(final[:3, 3] - hand[:3, 3]) < 1e-3
    assert np.allclose(final[:3, :3], hand[:3, :3], atol=0.02)  # the given turn, not the other
    top = planner.arm.hand_pose(lift.positions[-1])
    assert np.allclose(top[:3, 3], hand[:3, 3] + (0.0, 0.0, 0.10), atol=1e-3)
    # The approach ends 0.30 m above the grasp, straight above it (a top grasp).
    above = planner.arm.hand_pose(reach.positions[0])
    assert np.allclose(above[:3, 3], hand[:3, 3] + (0.0, 0.0, 0.30), atol=1e-3)


def test_a_side_grasp_descends_then_approaches_along_hand_z(planner: MotionPlanner) -> None:
    """Hand z along base +y (a side grasp): straight above the pre-grasp pose, down to it,
    then along base y into the grasp."""
    approach = np.array([0.0, 1.0, 0.0])
    hand = np.eye(4)
    hand[:3, :3] = np.column_stack([np.cross((0.0, 0.0, 1.0), approach), (0.0, 0.0, 1.0),
                                    approach])
    tip = np.array([0.45, 0.0, CELL.table_z + 0.05])
    hand[:3, 3] = tip - TCP * approach
    motion = planner.grasp(hand, CAPTURE, 0.10, 0.05)
    assert isinstance(motion, GraspMotion), motion
    tips = motion.reach.tool_targets
    pre = tip - 0.10 * approach
    assert np.allclose(tips[0], pre + (0.0, 0.0, 0.30), atol=1e-9)  # 0.30 above the grasp
    vertical = tips[np.abs(tips[:, 1] - pre[1]) < 1e-9]
    horizontal = tips[np.abs(tips[:, 2] - tip[2]) < 1e-9]
    assert np.ptp(vertical[:, :2], axis=0).max() < 1e-9 and len(vertical) >= 10
    assert np.ptp(horizontal[:, [0, 2]], axis=0).max() < 1e-9 and len(horizontal) >= 5
    assert np.allclose(tips[-1], tip, atol=1e-9)
    assert np.allclose(motion.lift.tool_targets[-1], tip + (0.0, 0.0, 0.05), atol=1e-9)
    final = planner.arm.hand_pose(motion.reach.positions[-1])
    assert np.allclose(final[:3, :3], hand[:3, :3], atol=0.02)  # the given turn, not the other


def test_invalid_grasps_are_refused(planner: MotionPlanner) -> None:
    hand = np.eye(4)
    hand[:3, 3] = (0.45, 0.0, 0.4)
    skewed = hand.copy()
    skewed[0, 1] = 0.3
    assert planner.grasp(skewed, CAPTURE, 0.1, 0.1).reason == "invalid_input"
    assert "approach_distance" in planner.grasp(hand, CAPTURE, 0.0, 0.1).message
    assert "lift_height" in planner.grasp(hand, CAPTURE, 0.1, math.nan).message


def test_stop_holds_the_given_joints(planner: MotionPlanner) -> None:
    stop = planner.stop(CAPTURE)
    assert np.array_equal(stop.positions[0], CAPTURE) and np.all(stop.velocities == 0)
    assert stop.times.tolist() == [MotionConfig().stop_time] and stop.phases == ("stop",)


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="push_speed"):
        MotionConfig(push_speed=0.0)
    with pytest.raises(ValueError, match="velocity_scale"):
        MotionConfig(velocity_scale=1.5)
    with pytest.raises(ValueError, match="limit_margin"):
        MotionConfig(limit_margin=-0.1)


def test_an_fr3_push_uses_the_fr3_names_and_limits() -> None:
    """The same push for the FR3: its joint names, within its (different) limits, passing
    its envelope; the capture pose is valid for both arms."""
    plan = MotionPlanner(MotionConfig(arm_id="fr3")).push(
        np.array([0.45, 0.05, CELL.table_z + 0.03]), 0.7, 0.1, CAPTURE, CAPTURE)
    assert isinstance(plan, ArmTrajectory), plan
    assert plan.joint_names == arm_model("fr3").joint_names
    limits = FRANKA_LIMITS["fr3"]
    assert np.all(plan.positions >= limits.lower) and np.all(plan.positions <= limits.upper)
    assert SafetyEnvelope(SafetyConfig(arm_id="fr3")).check(plan) is None
    assert SafetyEnvelope(SafetyConfig(arm_id="panda")).check(plan).startswith(
        "structure: joint names")
