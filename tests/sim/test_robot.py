"""Tests for sim_bridge.cell.robot (with robot_config, trajectory, kinematics): the simulated
Panda in real PyBullet physics (no mocks).

Independent references: pinocchio's forward kinematics of the same URDF (pybullet_data's
``franka_panda/panda.urdf``) for the link poses; the analytic linear interpolation and the
trajectory's own points for the controller's reference; the URDF's joint limits.

Each test builds its own minimal world: a DIRECT BulletClient with gravity, a ground plane and
the robot (no tables, no objects).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from sim_bridge.cell.robot import PandaRobot
from sim_bridge.cell.robot_config import PANDA_HOME_JOINTS, TOOL_TIP_OFFSET, RobotConfig
from sim_bridge.cell.trajectory import InvalidTrajectory
from sim_bridge.quiet import connect_direct, pybullet_data

pytestmark = pytest.mark.sim

URDF = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
ARM = [f"panda_joint{i}" for i in range(1, 8)]
# A configuration in front of the robot, well inside the limits [rad].
READY = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])


class MiniWorld:
    """Plane + Panda, stepped like SimWorld: apply_control(sim_time) before every step."""

    def __init__(self, config: RobotConfig | None = None) -> None:
        self.client = connect_direct()
        self.client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.client.setGravity(0.0, 0.0, -9.8)
        self.client.loadURDF("plane.urdf", basePosition=(0.0, 0.0, -0.8))
        self.robot = PandaRobot(self.client, config or RobotConfig())
        self.steps = 0

    @property
    def sim_time(self) -> float:
        return self.steps * self.robot.time_step

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.robot.apply_control(self.sim_time)
            self.client.stepSimulation()
            self.steps += 1

    def run_until_done(self, max_steps: int) -> int:
        """Step until the trajectory is done; the number of steps taken."""
        for n in range(max_steps):
            if self.robot.trajectory_done():
                return n
            self.step()
        raise AssertionError(f"trajectory not done after {max_steps} steps")

    def seconds(self, t: float) -> int:
        return round(t / self.robot.time_step)


@pytest.fixture
def world() -> Iterator[MiniWorld]:
    w = MiniWorld()
    yield w
    w.client.disconnect()


def arm(world: MiniWorld) -> np.ndarray:
    return world.robot.joint_positions()[:7]


# ------------------------------------------------------------------ kinematics
def test_joint_names_limits_and_home(world: MiniWorld) -> None:
    robot = world.robot
    assert robot.joint_names == (*ARM, "panda_finger_joint1", "panda_finger_joint2")
    lower, upper = robot.joint_limits
    np.testing.assert_allclose(
        lower, [-2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671]
    )
    np.testing.assert_allclose(upper, [2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671])
    np.testing.assert_allclose(arm(world), PANDA_HOME_JOINTS)
    assert robot.gripper_width() == pytest.approx(0.08)
    assert robot.joint_positions().shape == robot.joint_velocities().shape == (9,)


def test_link_poses_match_pinocchio_forward_kinematics(world: MiniWorld) -> None:
    model = pin.buildModelFromUrdf(str(URDF))
    data = model.createData()
    robot = world.robot
    lower, upper = robot.joint_limits
    rng = np.random.default_rng(0)
    links = ("panda_link3", "panda_link7", "panda_hand", "panda_leftfinger")
    for _ in range(20):
        q = rng.uniform(lower, upper)
        width = float(rng.uniform(0.0, 0.08))
        robot.reset_joints(q, gripper_width=width)
        q_pin = pin.neutral(model)
        for name, value in zip(robot.joint_names, [*q, width / 2, width / 2], strict=True):
            q_pin[model.joints[model.getJointId(name)].idx_q] = value
        pin.framesForwardKinematics(model, data, q_pin)
        for link in links:
            expected = data.oMf[model.getFrameId(link)].homogeneous
            np.testing.assert_allclose(robot.link_pose(link), expected, atol=1e-6, err_msg=link)
        hand = data.oMf[model.getFrameId("panda_hand")].homogeneous
        # The off-line FK (kinematic copy) agrees too, for the hand and the tool tip.
        np.testing.assert_allclose(robot.link_pose("panda_hand", q), hand, atol=1e-6)
        tip = hand[:3, 3] + TOOL_TIP_OFFSET * hand[:3, 2]
        np.testing.assert_allclose(robot.tool_pose()[:3, 3], tip, atol=1e-6)
        np.testing.assert_allclose(robot.tool_pose(q)[:3, :3], hand[:3, :3], atol=1e-6)
    np.testing.assert_allclose(robot.link_pose("panda_link0"), np.eye(4))
    with pytest.raises(ValueError, match="unknown link"):
        robot.link_pose("panda_link9")


def test_ik_round_trip_within_1mm(world: MiniWorld) -> None:
    robot = world.robot
    lower, upper = robot.joint_limits
    rng = np.random.default_rng(1)
    before = robot.joint_positions()
    for _ in range(15):
        # Reachable targets: FK of random configurations around the ready pose.
        q_true = np.clip(READY + rng.uniform(-0.6, 0.6, size=7), lower + 0.05, upper - 0.05)
        target = robot.tool_pose(q_true)
        q = robot.solve_ik(target, READY)
        assert q is not None
        assert np.all(q >= lower) and np.all(q <= upper)
        reached = robot.tool_pose(q)
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) <= 1e-3
        cos_angle = (np.trace(reached[:3, :3].T @ target[:3, :3]) - 1.0) / 2.0
        assert np.arccos(np.clip(cos_angle, -1.0, 1.0)) <= 1e-2
    # IK and off-line FK never touch the simulated robot.
    np.testing.assert_array_equal(robot.joint_positions(), before)


def test_ik_out_of_reach_returns_none(world: MiniWorld) -> None:
    target = world.robot.tool_pose(READY)
    target[:3, 3] = [1.5, 0.0, 0.3]  # 1.5 m away: the Panda reaches about 0.85 m
    assert world.robot.solve_ik(target, READY) is None


# ------------------------------------------------------------------ trajectory
def test_tracker_reaches_goal_in_any_joint_order(world: MiniWorld) -> None:
    robot = world.robot
    start = arm(world)
    order = ARM[::-1]  # names may come in any order; the controller maps them
    positions = np.array([(start + READY) / 2.0, READY])[:, ::-1]
    velocities = np.zeros((2, 7))
    velocities[0] = ((READY - start) / 2.0)[::-1]  # 0.5 * (goal - start) per second
    robot.set_trajectory(order, [1.0, 2.0], positions, velocities)
    assert not robot.trajectory_done()  # pending until the next control update
    errors = []
    for _ in range(world.seconds(2.0)):
        world.step()
        errors.append(np.max(np.abs(robot.tracking_error())))
    steps = world.run_until_done(world.seconds(1.0))
    assert steps <= 5
    assert np.max(np.abs(arm(world) - READY)) <= robot.config.tracking_tolerance
    assert max(errors) < 0.02  # tracks the whole way, not just at the end
    world.step(world.seconds(0.5))  # and holds the goal
    assert np.max(np.abs(arm(world) - READY)) < 1e-3
    assert robot.trajectory_done()


def test_reference_passes_through_points_and_is_linear_without_velocities(
    world: MiniWorld,
) -> None:
    robot = world.robot
    start = arm(world)
    # Positions only: linear interpolation from the current state (the JTC's behaviour).
    robot.set_trajectory(ARM, [1.0], READY[None])
    world.step(world.seconds(0.5) + 1)  # the last update sampled t = 0.5 s
    np.testing.assert_allclose(robot.commanded_positions(), (start + READY) / 2.0, atol=1e-9)
    world.run_until_done(world.seconds(2.0))
    # With velocities (cubic Hermite): the reference is exactly each point at its time.
    points = np.array([READY + 0.2, READY - 0.1, READY])
    velocities = np.array([np.full(7, -0.1), np.full(7, -0.1), np.zeros(7)])
    robot.set_trajectory(ARM, [0.5, 1.0, 1.5], points, velocities)
    start_steps = world.steps  # the next update activates it: t = 0 there
    for k, t in enumerate((0.5, 1.0, 1.5)):
        world.step(start_steps + world.seconds(t) + 1 - world.steps)
        np.testing.assert_allclose(robot.commanded_positions(), points[k], atol=1e-9)


def test_new_trajectory_replaces_the_old_one_midway(world: MiniWorld) -> None:
    robot = world.robot
    goal_a = READY
    goal_b = READY + np.array([0.4, 0.2, -0.3, 0.3, 0.2, -0.3, 0.5])
    robot.set_trajectory(ARM, [3.0], goal_a[None], np.zeros((1, 7)))
    world.step(world.seconds(1.0))
    before_switch = robot.commanded_positions()
    robot.set_trajectory(ARM, [1.5], goal_b[None], np.zeros((1, 7)))
    world.step()
    # The new trajectory starts from the old one's commanded state: no jump in the reference.
    assert np.max(np.abs(robot.commanded_positions() - before_switch)) < 0.01
    world.step(world.seconds(1.5))
    world.run_until_done(world.seconds(1.0))
    assert np.max(np.abs(arm(world) - goal_b)) <= robot.config.tracking_tolerance
    world.step(world.seconds(2.0))  # long past the old trajectory's end: still at B
    assert np.max(np.abs(arm(world) - goal_b)) < 1e-3


def _valid() -> dict:
    return {
        "joint_names": list(ARM),
        "times": [1.0, 2.0],
        "positions": np.array([READY, READY]),
        "velocities": np.zeros((2, 7)),
    }


def _with(**changes: object) -> dict:
    message = _valid()
    message.update(changes)
    return message


def _edit(key: str, index: tuple, value: float) -> dict:
    message = _valid()
    array = np.array(message[key], dtype=np.float64)
    array[index] = value
    message[key] = array
    return message


INVALID = {
    "missing joint": (_with(joint_names=ARM[:6], positions=np.zeros((2, 6))), "missing joints"),
    "unknown joint": (_with(joint_names=[*ARM[:6], "panda_finger_joint1"]), "unknown joints"),
    "duplicate joint": (_with(joint_names=[*ARM[:6], ARM[0]]), "duplicate"),
    "empty joint names": (_with(joint_names=[]), "empty joint_names"),
    "no points": (_with(times=[], positions=np.zeros((0, 7)), velocities=None), "non-empty"),
    "non-increasing times": (_with(times=[1.0, 1.0]), "strictly increasing"),
    "decreasing times": (_with(times=[2.0, 1.0]), "strictly increasing"),
    "negative time": (_with(times=[-0.5, 1.0]), ">= 0"),
    "NaN time": (_edit("times", (1,), np.nan), "finite"),
    "NaN position": (_edit("positions", (0, 3), np.nan), "finite"),
    "inf velocity": (_edit("velocities", (0, 2), np.inf), "finite"),
    "beyond joint limit": (_edit("positions", (1, 3), 0.5), "outside the limits"),
    "below joint limit": (_edit("positions", (0, 0), -3.0), "outside the limits"),
    "nonzero final velocity": (_edit("velocities", (1, 6), 0.1), "last point must be zero"),
    "positions shape": (_with(positions=np.zeros((3, 7))), r"positions must be \(2, 7\)"),
    "velocities shape": (_with(velocities=np.zeros((2, 6))), r"velocities must be \(2, 7\)"),
}


@pytest.mark.parametrize("message, reason", INVALID.values(), ids=INVALID.keys())
def test_invalid_trajectory_is_rejected_and_the_arm_holds(
    world: MiniWorld, message: dict, reason: str
) -> None:
    robot = world.robot
    hold = arm(world)
    with pytest.raises(InvalidTrajectory, match=reason):
        robot.set_trajectory(**message)
    world.step(world.seconds(1.0))
    assert robot.trajectory_done()
    assert np.max(np.abs(arm(world) - hold)) < 1e-3


def test_invalid_trajectory_does_not_disturb_the_active_one(world: MiniWorld) -> None:
    robot = world.robot
    robot.set_trajectory(ARM, [1.0], READY[None], np.zeros((1, 7)))
    world.step(world.seconds(0.5))
    with pytest.raises(InvalidTrajectory):
        robot.set_trajectory(ARM, [1.0], np.full((1, 7), np.nan))
    assert isinstance(InvalidTrajectory("x"), ValueError)
    world.step(world.seconds(0.5))
    world.run_until_done(world.seconds(1.0))
    assert np.max(np.abs(arm(world) - READY)) <= robot.config.tracking_tolerance


def test_reset_joints_teleports_and_validates(world: MiniWorld) -> None:
    robot = world.robot
    robot.set_trajectory(ARM, [5.0], READY[None], np.zeros((1, 7)))
    world.step(10)
    robot.reset_joints(READY, gripper_width=0.02)  # drops the trajectory
    np.testing.assert_allclose(arm(world), READY)
    assert robot.trajectory_done()
    world.step(world.seconds(0.5))
    assert np.max(np.abs(arm(world) - READY)) < 1e-3
    with pytest.raises(ValueError, match="outside the joint limits"):
        robot.reset_joints(np.array([0.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match="7 finite"):
        robot.reset_joints(np.zeros(6))


def test_reset_controller_holds_a_restored_state(world: MiniWorld) -> None:
    robot = world.robot
    robot.set_trajectory(ARM, [1.0], READY[None], np.zeros((1, 7)))
    world.step(world.seconds(0.5))  # mid-motion, gripper open
    saved = world.client.saveState()
    snapshot = robot.joint_positions()
    robot.set_gripper(0.0)
    world.step(world.seconds(1.0))
    world.client.restoreState(saved)
    robot.reset_controller()
    world.step(world.seconds(1.0))
    # Neither the old trajectory nor the closing gripper carries on after the restore.
    assert robot.trajectory_done()
    assert np.max(np.abs(robot.joint_positions() - snapshot)) < 2e-3


# --------------------------------------------------------------------- gripper
def test_fingers_open_and_close_to_the_commanded_width(world: MiniWorld) -> None:
    robot = world.robot
    for width in (0.0, 0.08, 0.03):
        robot.set_gripper(width)
        world.step(world.seconds(1.0))
        assert robot.gripper_width() == pytest.approx(width, abs=1e-3)
        fingers = robot.joint_positions()[7:]
        assert fingers[0] == pytest.approx(fingers[1], abs=1e-4)  # symmetric
        assert np.linalg.norm(robot.joint_velocities()[7:]) < 1e-3  # at rest
    with pytest.raises(ValueError, match="gripper width"):
        robot.set_gripper(0.09)


# ---------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "changes",
    [
        {"arm_id": "not an id"},
        {"home_joints": (0.0,) * 6},
        {"base_orientation": (0.0, 0.0, 0.0, 2.0)},
        {"position_gain": 0.0},
        {"velocity_gain": 1.5},
        {"tracking_tolerance": float("nan")},
        {"home_gripper_width": 0.1},
        {"finger_lateral_friction": -0.1},
        {"max_joint_velocity": (1.0,) * 6 + (0.0,)},
    ],
)
def test_robot_config_rejects_bad_values(changes: dict) -> None:
    with pytest.raises(ValueError):
        RobotConfig(**changes)


def test_robot_rejects_names_not_in_the_urdf() -> None:
    client = connect_direct()
    try:
        with pytest.raises(ValueError, match="base link"):
            PandaRobot(client, RobotConfig(arm_id="fr3"))
    finally:
        client.disconnect()
