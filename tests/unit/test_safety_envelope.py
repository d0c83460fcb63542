"""The safety envelope (sqpd_core.planning.safety): a property test over 10 000 random pushes
in and around the workspace through plan + envelope, each passing trajectory checked
independently by dense forward kinematics of the controller's cubic Hermite interpolant;
crafted bad trajectories, at least one per rule, that the envelope refuses; the goal checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sqpd_core.cell import DEFAULT_CAPTURE_JOINTS, CellGeometry
from sqpd_core.kinematics import FRANKA_LIMITS, arm_model
from sqpd_core.planning.gripper import GripperModel
from sqpd_core.planning.safety import SafetyConfig, SafetyEnvelope
from sqpd_core.planning.trajectory import ArmTrajectory, MotionConfig, MotionPlanner

CELL = CellGeometry()
CAPTURE = np.array(DEFAULT_CAPTURE_JOINTS)
PUSHES_PER_EXAMPLE = 1000  # planned in one batch: the vectorised IK is 3x cheaper per push
EXAMPLES = 10  # 10 x 1000 = 10 000 pushes
#: Dense check: one sample per this much tool-tip chord between two points, at least 8 [m].
SAMPLE_CHORD = 0.004


@pytest.fixture(scope="module")
def planner() -> MotionPlanner:
    return MotionPlanner(MotionConfig())


@pytest.fixture(scope="module")
def envelope() -> SafetyEnvelope:
    return SafetyEnvelope(SafetyConfig())


def _corners() -> np.ndarray:
    """(32, 3) corners of the gripper boxes, fingers fully open, hand frame [m] (built here
    from GripperModel.boxes, not taken from the envelope)."""
    gripper = GripperModel()
    centers, halves = gripper.boxes(gripper.max_width)
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    return (centers[:, None] + signs[None] * halves[:, None]).reshape(-1, 3)


CORNERS = _corners()


ARM = arm_model("panda")


def _world_corners(q: np.ndarray) -> np.ndarray:
    """(M, 32, 3) gripper corners in the base frame [m] at joints (M, 7)."""
    hand = ARM.hand_poses(q)
    rotated = (hand[:, :3, :3].reshape(-1, 3) @ CORNERS.T).reshape(len(hand), 3, -1)
    return rotated.transpose(0, 2, 1) + hand[:, None, :3, 3]


def dense_samples(trajectory: ArmTrajectory) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions and velocities (S, 7) of the controller's cubic Hermite interpolant
    (knot 0 = the start at rest), sampled uniformly in time on every segment, densely: at least
    8 samples, one per SAMPLE_CHORD of the chord of the farthest-moving gripper corner. Written
    here from the Hermite basis."""
    t = np.concatenate([[0.0], trajectory.times])
    q = np.vstack([trajectory.start, trajectory.positions])
    v = np.vstack([np.zeros(7), trajectory.velocities])
    corners = _world_corners(q)
    chord = np.linalg.norm(np.diff(corners, axis=0), axis=2).max(axis=1)
    count = 8 + np.ceil(chord / SAMPLE_CHORD).astype(int)
    seg = np.repeat(np.arange(len(count)), count)
    s = np.concatenate([np.linspace(0.0, 1.0, n) for n in count])[:, None]
    h = (t[seg + 1] - t[seg])[:, None]
    p0, p1, v0, v1 = q[seg], q[seg + 1], v[seg], v[seg + 1]
    pos = ((1 + 2 * s) * (1 - s) ** 2 * p0 + s * (1 - s) ** 2 * h * v0
           + s * s * (3 - 2 * s) * p1 + s * s * (s - 1) * h * v1)
    vel = ((6 * s * s - 6 * s) * (p0 - p1) / h + (1 - s) * (1 - 3 * s) * v0
           + s * (3 * s - 2) * v1)
    return pos, vel


def violations(trajectories: list[ArmTrajectory], config: SafetyConfig) -> list[str]:
    """What the dense samples of each trajectory break: workspace box (every gripper corner),
    table clearance, joint position and velocity limits."""
    limits = FRANKA_LIMITS[config.arm_id]
    (x0, x1), (y0, y1), _ = config.cell.workspace_bounds
    low = np.array([x0 - config.margin_back, y0 - config.margin_side,
                    config.cell.table_z + config.min_height])
    high = np.array([x1 + config.margin_front, y1 + config.margin_side,
                     config.cell.table_z + config.ceiling])
    found = []
    for i, trajectory in enumerate(trajectories):
        pos, vel = dense_samples(trajectory)
        world = _world_corners(pos)
        worst = min(np.min(world.min(axis=(0, 1)) - low), np.min(high - world.max(axis=(0, 1))))
        if worst < 0.0:
            found.append(f"{i}: gripper {-worst:.2e} m outside the box or below the clearance")
        if np.any(pos < limits.lower) or np.any(pos > limits.upper):
            found.append(f"{i}: joint position limits")
        if np.any(np.abs(vel) > np.array(limits.velocity)):
            found.append(f"{i}: joint velocity {np.max(np.abs(vel) / limits.velocity):.3f} of "
                         f"the limit")
    return found




def random_pushes(rng: np.random.Generator, count: int) -> tuple[np.ndarray, ...]:
    """``count`` pushes: start uniform in the workspace grown by 10 cm in x and y and 5 cm
    below the table to 5 cm above the workspace top, yaw in [-pi, pi), distance in [-2, 12]
    cm (<= 0 is invalid, the cell's push is 10 cm)."""
    (x0, x1), (y0, y1), (z0, z1) = CELL.workspace_bounds
    start = rng.uniform([x0 - 0.1, y0 - 0.1, z0 - 0.05], [x1 + 0.1, y1 + 0.1, z1 + 0.05],
                        size=(count, 3))
    return start, rng.uniform(-math.pi, math.pi, count), rng.uniform(-0.02, 0.12, count)


def plan_and_check(planner: MotionPlanner, envelope: SafetyEnvelope, rng: np.random.Generator,
                   count: int) -> tuple[list, list[str | None]]:
    """Plans and envelope verdicts of ``count`` random pushes from the capture pose and back."""
    start, yaw, distance = random_pushes(rng, count)
    plans = planner.push_batch(start, yaw, distance, CAPTURE, CAPTURE)
    verdicts = [envelope.check(p) if isinstance(p, ArmTrajectory) else "not planned"
                for p in plans]
    return plans, verdicts


# One example is a batch of pushes planned together (vectorised IK): hypothesis draws its seed.
@settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1))
def test_no_trajectory_that_passes_the_envelope_leaves_the_box_or_the_limits(
        planner: MotionPlanner, envelope: SafetyEnvelope, seed: int) -> None:
    """10 examples x 1000 pushes = 10 000 random pushes (:func:`random_pushes`); every planned
    trajectory the envelope passes is sampled densely and checked by FK here."""
    plans, verdicts = plan_and_check(planner, envelope, np.random.default_rng(seed),
                                     PUSHES_PER_EXAMPLE)
    passed = [p for p, v in zip(plans, verdicts, strict=True) if v is None]
    assert violations(passed, envelope.config) == []


def test_the_random_pushes_exercise_every_outcome(planner: MotionPlanner,
                                                  envelope: SafetyEnvelope) -> None:
    """The property is not vacuous: of 500 pushes of the same distribution (seed 1), measured
    30 % pass, 9 % are refused for the box, 5 % for the table, 16 % have an invalid distance,
    the rest have no IK solution. And the dense check finds a real violation in every
    trajectory the envelope refused because it leaves the box or the table clearance."""
    plans, verdicts = plan_and_check(planner, envelope, np.random.default_rng(1), 500)
    leaving = [p for p, v in zip(plans, verdicts, strict=True)
               if v is not None and v.split(":")[0] in ("workspace box", "table")
               and " leaves " in v]
    assert leaving and all(violations([p], envelope.config) for p in leaving)
    kinds = [("passed" if v is None else v.split(":")[0]) if isinstance(p, ArmTrajectory)
             else p.reason for p, v in zip(plans, verdicts, strict=True)]
    share = {k: kinds.count(k) / len(kinds) for k in set(kinds)}
    print(f"outcomes of 500 random pushes: {share}")
    assert share["passed"] > 0.2
    assert share["workspace box"] > 0.03 and share["table"] > 0.03
    assert share["invalid_input"] > 0.05


# --- crafted bad trajectories, one or more per rule --------------------------------------------


@pytest.fixture(scope="module")
def good(planner: MotionPlanner, envelope: SafetyEnvelope) -> ArmTrajectory:
    """A planned push at the workspace centre, 2 cm above the table, from the capture pose."""
    plan = planner.push(np.array([0.40, 0.0, CELL.table_z + 0.02]), 0.3, 0.1, CAPTURE, CAPTURE)
    assert isinstance(plan, ArmTrajectory)
    assert envelope.check(plan) is None
    return plan


def _with(trajectory: ArmTrajectory, **changes: object) -> ArmTrajectory:
    fields = {name: getattr(trajectory, name) for name in ArmTrajectory.__dataclass_fields__}
    fields.update(changes)
    return ArmTrajectory(**fields)


def _transit(start: np.ndarray, end: np.ndarray, duration: float) -> ArmTrajectory:
    """A one-point rest-to-rest move (what the planner's transits are)."""
    return ArmTrajectory(arm_model("panda").joint_names, start, np.array([duration]),
                         end[None].copy(), np.zeros((1, 7)), ("approach",), np.zeros((1, 3)))


def test_structure_rule(good: ArmTrajectory, envelope: SafetyEnvelope) -> None:
    assert envelope.check(_with(good, joint_names=arm_model("fr3").joint_names)).startswith(
        "structure: joint names")
    positions = good.positions.copy()
    positions[5, 2] = np.nan
    assert envelope.check(_with(good, positions=positions)).startswith("structure: non-finite")
    empty = _with(good, times=np.zeros(0), positions=np.zeros((0, 7)),
                  velocities=np.zeros((0, 7)), phases=(), tool_targets=np.zeros((0, 3)))
    assert envelope.check(empty) == "structure: no points"


def test_timing_rule(good: ArmTrajectory, envelope: SafetyEnvelope) -> None:
    times = good.times - good.times[0]
    assert "first time_from_start must be > 0" in envelope.check(_with(good, times=times))
    times = good.times.copy()
    times[10] = times[9]
    assert "not increasing at point 10" in envelope.check(_with(good, times=times))
    velocities = good.velocities.copy()
    velocities[-1, 0] = 1e-3
    assert "nonzero final velocity" in envelope.check(_with(good, velocities=velocities))


def test_joint_limit_rule_at_a_point_and_between_points(good: ArmTrajectory,
                                                        envelope: SafetyEnvelope) -> None:
    upper = FRANKA_LIMITS["panda"].upper[3]
    positions = good.positions.copy()
    positions[3, 3] = upper + 0.05
    assert envelope.check(_with(good, positions=positions)).startswith(
        "joint limits: panda_joint4")
    # Both knots inside joint 7's limit (the hand above the push start, turned about its axis);
    # the velocity at the first carries the cubic beyond it.
    upper = FRANKA_LIMITS["panda"].upper[6]
    start = good.positions[0].copy()
    start[6] = upper - 0.01
    end = start.copy()
    end[6] = upper - 0.02
    bulge = ArmTrajectory(good.joint_names, start, np.array([1.0, 2.0]), np.stack([end, end]),
                          np.stack([np.eye(7)[6] * 0.2, np.zeros(7)]), ("push", "push"),
                          np.zeros((2, 3)))
    assert envelope.check(bulge).startswith("joint limits: panda_joint7")
    assert envelope.check(_with(bulge, velocities=np.zeros((2, 7)))) is None


def test_velocity_rule_at_the_points_and_between_them(good: ArmTrajectory,
                                                      envelope: SafetyEnvelope) -> None:
    assert envelope.check(_with(good, times=good.times / 4, velocities=good.velocities * 4)
                          ).startswith("velocity:")
    # Zero velocity at both knots, the cubic peaks at 1.5 x the chord speed in between.
    end = CAPTURE.copy()
    end[0] += 0.5
    fast = 1.5 * 0.5 / (0.8 * FRANKA_LIMITS["panda"].velocity[0])  # exactly the allowed peak
    assert envelope.check(_transit(CAPTURE, end, fast * 0.99)).startswith(
        "velocity: panda_joint1")
    assert envelope.check(_transit(CAPTURE, end, fast * 1.01)) is None


def test_box_rule_at_a_point_and_between_points(good: ArmTrajectory,
                                                envelope: SafetyEnvelope) -> None:
    """A joint-1 turn that takes the hand from above the push start out to the left is
    refused; so is a joint-1 swing whose two ends are inside the box but whose arc in between
    bulges out through the front wall."""
    above = good.positions[0]
    left = above.copy()
    left[0] += 1.2
    assert envelope.margins(left[None]).min() < 0
    assert envelope.check(_transit(above, left, 5.0)).startswith(
        "workspace box: the gripper leaves the y max (left) wall")
    reach = np.array([0.0, 0.4, 0.0, -1.06, 0.0, 1.6, 0.785])  # hand out front
    a, b = reach.copy(), reach.copy()
    a[0], b[0] = 0.4, -0.4
    middle = envelope.margins(reach[None])[0]
    assert envelope.margins(np.stack([a, b])).min() > 0 and middle[1] < 0, middle
    verdict = envelope.check(_transit(a, b, 5.0))
    assert verdict.startswith("workspace box: the gripper leaves the x max (front) wall"), verdict


def test_table_rule(planner: MotionPlanner, envelope: SafetyEnvelope) -> None:
    """A push planned 1 cm below the table top (the planner does not judge the cell) is refused
    for the table; the same push at the table top passes."""
    low = planner.push(np.array([0.40, 0.0, CELL.table_z - 0.01]), 0.3, 0.1, CAPTURE, CAPTURE)
    assert isinstance(low, ArmTrajectory)
    assert envelope.check(low).startswith("table: the gripper leaves the table clearance wall")
    at = planner.push(np.array([0.40, 0.0, CELL.table_z]), 0.3, 0.1, CAPTURE, CAPTURE)
    assert isinstance(at, ArmTrajectory) and envelope.check(at) is None


# --- goal checks -------------------------------------------------------------------------------


@pytest.mark.parametrize(("start", "yaw", "distance", "words"), [
    ((math.nan, 0.0, 0.3), 0.0, 0.1, "must be finite"),
    ((0.4, 0.0, 0.3), math.inf, 0.1, "must be finite"),
    ((0.4, 0.0, 0.3), 0.0, math.nan, "must be finite"),
    ((0.4, 0.0, 0.3), 0.0, 0.0, "distance must be in (0, 0.1]"),
    ((0.4, 0.0, 0.3), 0.0, -0.05, "distance must be in (0, 0.1]"),
    ((0.4, 0.0, 0.3), 0.0, 0.25, "distance must be in (0, 0.1]"),
    ((0.9, 0.0, 0.3), 0.0, 0.1, "push start x = 0.9000 m outside the workspace"),
    ((0.4, -0.3, 0.3), 0.0, 0.1, "push start y = -0.3000 m outside"),
    ((0.4, 0.0, 0.2), 0.0, 0.1, "push start z = 0.2000 m outside"),
])
def test_push_goal_check_refuses(envelope: SafetyEnvelope, start: tuple[float, float, float],
                                 yaw: float, distance: float, words: str) -> None:
    assert words in envelope.push_goal_error(np.array(start), yaw, distance)


def test_push_goal_check_accepts_the_workspace_corners(envelope: SafetyEnvelope) -> None:
    (x0, x1), (y0, y1), (z0, z1) = CELL.workspace_bounds
    for start in ((x0, y0, z0), (x1, y1, z1)):
        assert envelope.push_goal_error(np.array(start), 1.0, 0.1) == ""


@pytest.mark.parametrize(("position", "quaternion", "width", "force", "words"), [
    ((0.4, 0.0, 0.4), (1.0, 0.0, 0.0, 0.0), 0.05, 10.0, ""),
    ((0.4, 0.0, 0.3), (1.0, 0.0, 0.0, 0.0), 0.05, 10.0, "tool tip z = 0.1966 m outside"),
    ((0.4, 0.0, 0.3), (1.0, 0.0, 0.0, 0.1), 0.05, 10.0, "unit quaternion"),
    ((0.4, math.nan, 0.3), (1.0, 0.0, 0.0, 0.0), 0.05, 10.0, "must be finite"),
    ((0.4, 0.0, 0.3), (1.0, 0.0, 0.0, 0.0), 0.0, 10.0, "width must be in (0, 0.08]"),
    ((0.4, 0.0, 0.3), (1.0, 0.0, 0.0, 0.0), 0.09, 10.0, "width must be in (0, 0.08]"),
    ((0.4, 0.0, 0.3), (1.0, 0.0, 0.0, 0.0), 0.05, 0.0, "force must be > 0"),
    ((0.4, 0.0, 0.5), (1.0, 0.0, 0.0, 0.0), 0.05, 10.0, ""),  # hand above, tool tip in the box
    ((0.4, 0.0, 0.6), (1.0, 0.0, 0.0, 0.0), 0.05, 10.0, "tool tip z = 0.4966 m outside"),
])
def test_grasp_goal_check(envelope: SafetyEnvelope, position: tuple[float, ...],
                          quaternion: tuple[float, ...], width: float, force: float,
                          words: str) -> None:
    error = envelope.grasp_goal_error(np.array(position), np.array(quaternion), width, force,
                                      0.0, 0.0)
    assert (error == "") if not words else (words in error), error


def test_a_grasp_that_lowers_the_wrist_onto_the_table_is_refused(
        planner: MotionPlanner, envelope: SafetyEnvelope) -> None:
    """Rule 7: of the grasps of a 6 cm cylinder that pass every other rule, the side grasps
    whose wrist centre comes below 13 cm above the table (as in a simulated trial whose wrist
    links stalled on the table top) are refused, naming the phase; top grasps pass, and so
    does a push."""
    from sqpd_core.data.objects import ShapeClass
    from sqpd_core.geometry import se2_pose
    from sqpd_core.planning.grasp import GraspConfig, GraspKind, grasp_candidates
    from sqpd_core.planning.trajectory import PlanFailure

    pose = se2_pose(np.array([0.45]), np.array([0.1]), np.zeros(1))[0]
    pose[2, 3] = CELL.table_z + 0.05
    grasps = grasp_candidates(pose, np.array([0.03, 0.03, 0.05]), ShapeClass.CYLINDER,
                              GraspConfig())
    frame = f"{envelope.arm.arm_id}_link6"
    without_rule = SafetyEnvelope(SafetyConfig(min_wrist_height=0.0))
    refused, passed = [], []
    for hand, kind in zip(grasps.hand, grasps.kind, strict=True):
        motion = planner.grasp(hand, CAPTURE, 0.10, 0.10)
        if isinstance(motion, PlanFailure) or without_rule.check(motion.reach) is not None:
            continue  # refused by another rule, or no plan
        lowest = min(envelope.arm.frame_pose(frame, q)[2, 3]
                     for q in motion.reach.positions) - CELL.table_z
        reason = envelope.check(motion.reach)
        (passed if reason is None else refused).append((kind, lowest, reason))
    assert refused and all(k is GraspKind.SIDE and low < 0.13 and r.startswith("wrist:")
                           and ("(descend)" in r or "(approach)" in r)
                           for k, low, r in refused), refused
    assert any(k is GraspKind.TOP for k, _, _ in passed)
    assert all(low >= 0.13 for _, low, _ in passed)
    push = planner.push(np.array([0.40, 0.0, CELL.table_z + 0.01]), 0.3, 0.1, CAPTURE, CAPTURE)
    assert envelope.check(push) is None
    with pytest.raises(ValueError, match="wrist_samples"):
        SafetyConfig(wrist_samples=-1)
