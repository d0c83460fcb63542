"""push_executor with sim_bridge, both as processes over real Fast DDS: a push moves the box in
front of it (ground truth /sim/object_poses) with the tool on the commanded line, a grasp lifts
a small box, malformed goals are refused with their reason while the node keeps serving, a
second goal while one runs is refused as busy, a cancel stops the arm; the node's parameters
are those of sqpd_params.yaml and a bad one stops it at start.

Every wait is on an event (a result, a message, a process exit) with a generous timeout.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import Point, PoseArray
from rclpy.action import ActionClient
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from sqpd_core.cell import DEFAULT_CAPTURE_JOINTS, CellGeometry
from sqpd_core.data.objects import ShapeClass
from sqpd_core.dynamics.interface import ObjectSet
from sqpd_core.geometry import pose_from_pos_quat, pose_to_pos_quat
from sqpd_core.kinematics import arm_model
from sqpd_core.planning.grasp import GraspConfig, GraspPlanner
from sqpd_core.planning.gripper import GripperModel, PushToolConfig, Scene, push_hand_poses
from sqpd_core.planning.push_sampler import footprint_support
from sqpd_interfaces.action import ExecuteGrasp, ExecutePush
from sqpd_interfaces.msg import Push
from sqpd_interfaces.srv import ResetScene
from sqpd_ros.conversions import pose_msg, superquadric_arrays
from sqpd_ros.runner import EXIT_BAD_PARAMETER
from tests.ros.test_node_lifecycle import (
    PARAMS_FILE,
    UNCLEAN,
    _cell_parameters,
    _check_descriptors,
    _values,
)

pytestmark = [pytest.mark.ros, pytest.mark.sim]

CELL = CellGeometry()
ARM = arm_model("panda")
TCP = GripperModel().tcp_offset
#: Scenes of the tests, seeds of the known set with one object: 6 is box_known_8 (6 x 6.2 x 5.8
#: cm) near the workspace centre, pushed; 9 is box_known_7 (6.4 x 6 x 2.8 cm), grasped. (The
#: heavier box_known_8 slips out of the simulated fingers on about half of its grasps: their
#: lateral friction is 0.1, the authors' value for pushing.)
SEED = 6
GRASP_SEED = 9
TIMEOUT = 180.0  # [s] for one push or grasp on a loaded machine


@pytest.fixture
def cell(launch, ros):
    """sim_bridge (one object) and push_executor on the simulation's /clock (a loaded machine
    runs the physics slower than real time), both up; the test's clients and recorders."""
    bridge = launch("sim_bridge", "--ros-args", "-p", "num_objects:=1", "-p", f"seed:={SEED}",
                    "-p", "use_sim_time:=true")
    executor = launch("push_executor", "--ros-args", "-p", "use_sim_time:=true")
    clients = {"push": ActionClient(ros.node, ExecutePush, "/sqpd/execute_push"),
               "grasp": ActionClient(ros.node, ExecuteGrasp, "/sqpd/execute_grasp")}
    record = {"states": [], "trajectories": [], "truth": []}
    ros.node.create_subscription(JointState, "/joint_states", record["states"].append, 100)
    ros.node.create_subscription(JointTrajectory, "/panda_arm_controller/joint_trajectory",
                                 record["trajectories"].append, 10)
    ros.node.create_subscription(PoseArray, "/sim/object_poses", record["truth"].append, 10)
    ready = lambda: (all(c.server_is_ready() for c in clients.values())  # noqa: E731
                     and len(record["states"]) > 5)
    assert ros.spin_until(ready, 90.0), bridge.log() + executor.log()
    _handshake(ros, clients["push"], _push_goal(np.array([0.4, 0.0, 0.3]), 0.0, 0.0))
    _handshake(ros, clients["grasp"], ExecuteGrasp.Goal(width=0.0, force=20.0))
    return bridge, executor, clients, record


def _handshake(ros, client: ActionClient, refused_goal, attempts: int = 10) -> None:
    """Send a goal the executor refuses (no motion) until its result comes back.

    ``server_is_ready`` means the client's request writers matched the server; the server's
    response writers can match the client's readers later, and a response sent before that is
    dropped ("failed to send response (timeout)"). One whole round trip shows both ways work.
    """
    for _ in range(attempts):
        sent = client.send_goal_async(refused_goal)
        if not ros.spin_until(sent.done, 3.0):
            continue
        result = sent.result().get_result_async()
        if ros.spin_until(result.done, 3.0):
            assert result.result().status == GoalStatus.STATUS_ABORTED
            return
    raise AssertionError(f"no round trip with the action server in {attempts} attempts")


def _reset(ros, seed: int = SEED) -> ObjectSet:
    client = ros.node.create_client(ResetScene, "/sim/reset_scene")
    assert ros.spin_until(client.service_is_ready, 30.0)
    response = ros.call(client, ResetScene.Request(object_set="known", num_objects=1, seed=seed),
                        timeout=60.0)
    assert response.success, response.message
    arrays = superquadric_arrays(response.objects)
    poses = pose_from_pos_quat(arrays["positions"], arrays["quaternions"])
    return ObjectSet(poses, arrays["sizes"], arrays["e1"], arrays["e2"], CELL.table_z)


def _run(ros, client: ActionClient, goal, feedback: list | None = None,
         timeout: float = TIMEOUT):
    """Send a goal and wait for its end: the result response (``status``, ``result``)."""
    on_feedback = None if feedback is None else (lambda m: feedback.append(m.feedback))
    sent = client.send_goal_async(goal, feedback_callback=on_feedback)
    assert ros.spin_until(sent.done, 30.0), "no goal response"
    handle = sent.result()
    assert handle.accepted, "push_executor accepts every goal (refusals are aborts)"
    result = handle.get_result_async()
    assert ros.spin_until(result.done, timeout), "no result in time"
    return result.result()


def _latest_truth(ros, record: dict, after: int) -> np.ndarray:
    """(3,) position of the object in the first /sim/object_poses newer than ``after``."""
    assert ros.spin_until(lambda: len(record["truth"]) > after, 30.0)
    p = record["truth"][-1].poses[0].position
    return np.array([p.x, p.y, p.z])


def _push_goal(start: np.ndarray, yaw: float, distance: float) -> ExecutePush.Goal:
    return ExecutePush.Goal(push=Push(start=Point(x=float(start[0]), y=float(start[1]),
                                                  z=float(start[2])), yaw=yaw,
                                      distance=distance))


def _tool_path_error(states: list[JointState], start: np.ndarray, yaw: float,
                     distance: float) -> np.ndarray:
    """Distances [m] of the measured tool tip from the commanded push line, at the joint
    states taken while the tool was on it (between 2 % and 98 % of it, within 1 cm of its
    height)."""
    tool = push_hand_poses(start[None], np.array([yaw]), PushToolConfig(), GripperModel())[0]
    a = tool[:3, 3] + TCP * tool[:3, 2]
    b = a + distance * np.array([math.cos(yaw), math.sin(yaw), 0.0])
    q = np.array([[dict(zip(m.name, m.position, strict=True))[n] for n in ARM.joint_names]
                  for m in states])
    hand = ARM.hand_poses(q)
    tips = hand[:, :3, 3] + TCP * hand[:, :3, 2]
    s = (tips - a) @ (b - a) / ((b - a) @ (b - a))
    on = (s > 0.02) & (s < 0.98) & (np.abs(tips[:, 2] - a[2]) < 0.01)
    return np.linalg.norm(a + s[on, None] * (b - a) - tips[on], axis=1)


def test_a_push_moves_the_box_in_front_of_it(cell, ros) -> None:
    """Yaw 0 through the box's centre, 1.5 cm behind its footprint, 1 cm above the table."""
    _, executor, clients, record = cell
    objects = _reset(ros)
    centre = objects.poses[0, :3, 3]
    support = footprint_support(objects.poses, objects.sizes, np.array([ShapeClass.BOX]),
                                np.array([[-1.0, 0.0]]))[0, 0]
    start = np.array([centre[0] - support - 0.015, centre[1], CELL.table_z + 0.01])
    truth_before = _latest_truth(ros, record, len(record["truth"]))
    record["states"].clear()
    feedback: list = []
    response = _run(ros, clients["push"], _push_goal(start, 0.0, 0.1), feedback)
    assert response.status == GoalStatus.STATUS_SUCCEEDED, (response.result.message,
                                                            executor.log())
    assert response.result.success and response.result.message == ""
    moved = _latest_truth(ros, record, len(record["truth"])) - truth_before
    print(f"box moved {moved[0] * 100:.1f} cm along the push, {moved[1] * 100:+.1f} cm across")
    assert 0.05 < moved[0] < 0.10 and abs(moved[1]) < 0.02
    phases = [f.phase for f in feedback]
    seen = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert seen == ["approach", "descend", "push", "retreat", "return"], seen
    progress = [f.progress for f in feedback]
    # non-decreasing up to float rounding (progress is computed from measured joint states)
    assert np.all(np.diff(progress) >= -1e-9) and progress[-1] > 0.9
    error = _tool_path_error(record["states"], start, 0.0, 0.1)
    print(f"tool-path error over DDS: {len(error)} joint states on the push line, max "
          f"{error.max() * 1e3:.2f} mm, RMS {np.sqrt(np.mean(error**2)) * 1e3:.2f} mm")
    assert len(error) > 30 and error.max() < 0.005
    sent = record["trajectories"][-1]
    assert len(sent.points) == 42 and sent.header.stamp.sec == sent.header.stamp.nanosec == 0
    assert list(sent.joint_names) == list(ARM.joint_names)
    assert not any(sign in executor.log() for sign in UNCLEAN)


BAD_PUSHES = [
    ((math.nan, 0.0, 0.3), 0.0, 0.1, "must be finite"),
    ((0.4, 0.0, 0.3), math.inf, 0.1, "must be finite"),
    ((0.9, 0.0, 0.3), 0.0, 0.1, "push start x = 0.9000 m outside the workspace"),
    ((0.4, 0.0, 0.1), 0.0, 0.1, "push start z = 0.1000 m outside the workspace"),
    ((0.4, 0.0, 0.3), 0.0, 0.0, "distance must be in (0, 0.1] m, got 0.0"),
    ((0.4, 0.0, 0.3), 0.0, -0.05, "distance must be in (0, 0.1] m, got -0.05"),
    ((0.4, 0.0, 0.3), 0.0, 0.5, "distance must be in (0, 0.1] m, got 0.5"),
]


def test_malformed_push_goals_are_refused_with_their_reason(cell, ros) -> None:
    _, executor, clients, record = cell
    for start, yaw, distance, words in BAD_PUSHES:
        response = _run(ros, clients["push"], _push_goal(np.array(start), yaw, distance),
                        timeout=30.0)
        assert response.status == GoalStatus.STATUS_ABORTED
        assert not response.result.success
        assert response.result.message.startswith("invalid goal: "), response.result.message
        assert words in response.result.message, response.result.message
    assert record["trajectories"] == [], "nothing was sent for a refused goal"
    assert executor.alive()
    assert "refused ExecutePush: invalid goal:" in executor.log()
    # The node keeps serving: a malformed grasp is refused too, with its reason.
    goal = ExecuteGrasp.Goal(hand=pose_msg(np.array([0.4, 0.0, 0.35]),
                                           np.array([1.0, 0.0, 0.0, 0.0])), width=0.0,
                             force=20.0)
    feedback: list = []
    response = _run(ros, clients["grasp"], goal, feedback, timeout=30.0)
    assert response.status == GoalStatus.STATUS_ABORTED
    assert "width must be in (0, 0.08] m" in response.result.message
    # A well-formed grasp the arm cannot do (the hand pointing up, from under the table) is
    # refused before any motion, without feedback: mpc_planner then tries its next grasp.
    goal.hand = pose_msg(np.array([0.4, 0.0, 0.30]), np.array([0.0, 0.0, 0.0, 1.0]))
    goal.width = 0.05
    response = _run(ros, clients["grasp"], goal, feedback, timeout=30.0)
    assert response.status == GoalStatus.STATUS_ABORTED
    assert response.result.message.startswith(("no plan", "safety envelope")), (
        response.result.message)
    assert feedback == [] and record["trajectories"] == []


def test_a_grasp_lifts_a_small_box(cell, ros) -> None:
    """The first valid grasp (appendix C.3 candidates, collision-free, IK) of the reset box,
    opened to its width + 1 cm, closed with 20 N; lifted by the default 10 cm."""
    _, executor, clients, record = cell
    objects = _reset(ros, GRASP_SEED)
    scene = Scene(objects.poses[None], objects.sizes, objects.e1, objects.e2, CELL.table_z)
    choice = GraspPlanner(GraspConfig()).best_grasps(scene, 0)[0]
    assert choice is not None
    before = _latest_truth(ros, record, len(record["truth"]))
    position, quaternion = pose_to_pos_quat(choice.hand)
    feedback: list = []
    response = _run(ros, clients["grasp"], ExecuteGrasp.Goal(
        hand=pose_msg(position, quaternion), width=min(choice.opening + 0.01, 0.08),
        force=20.0), feedback)
    assert response.status == GoalStatus.STATUS_SUCCEEDED, (response.result.message,
                                                            executor.log())
    assert response.result.success and response.result.holding
    assert abs(response.result.width - choice.opening) < 0.006, response.result.width
    rise = _latest_truth(ros, record, len(record["truth"]))[2] - before[2]
    print(f"grasp: fingers at {response.result.width * 1e3:.1f} mm on a "
          f"{choice.opening * 1e3:.1f} mm box, box lifted {rise * 1e3:.1f} mm")
    assert 0.08 < rise < 0.11
    phases = [f.phase for f in feedback]
    seen = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert seen == ["open", "approach", "descend", "close", "lift"], seen


def test_busy_and_cancel(cell, ros) -> None:
    """A second push while one runs is refused as busy; a cancel during the descent stops the
    arm where it is (it stays within 2 cm of the pose at the cancel) and ends CANCELED."""
    _, executor, clients, record = cell
    _reset(ros)
    feedback: list = []
    sent = clients["push"].send_goal_async(_push_goal(np.array([0.55, 0.15, 0.30]), 0.5, 0.1),
                                           feedback_callback=lambda m: feedback.append(
                                               m.feedback))
    assert ros.spin_until(sent.done, 30.0) and sent.result().accepted
    handle = sent.result()
    busy = _run(ros, clients["push"], _push_goal(np.array([0.4, 0.0, 0.3]), 0.0, 0.1),
                timeout=30.0)
    assert busy.status == GoalStatus.STATUS_ABORTED and busy.result.message.startswith("busy")
    assert ros.spin_until(lambda: feedback and feedback[-1].phase == "descend", TIMEOUT)
    cancel = handle.cancel_goal_async()
    assert ros.spin_until(cancel.done, 30.0)
    at_cancel = ARM.hand_pose(_arm(record["states"][-1]))[:3, 3]
    result = handle.get_result_async()
    assert ros.spin_until(result.done, 60.0)
    assert result.result().status == GoalStatus.STATUS_CANCELED
    stop = record["trajectories"][-1]
    assert len(stop.points) == 1 and list(stop.points[0].velocities) == [0.0] * 7
    n = len(record["states"])
    assert ros.spin_until(lambda: len(record["states"]) > n + 30, 30.0)
    rest = ARM.hand_pose(_arm(record["states"][-1]))[:3, 3]
    assert np.linalg.norm(rest - at_cancel) < 0.02
    assert np.abs(record["states"][-1].velocity[:7]).max() < 0.05


def _arm(msg: JointState) -> np.ndarray:
    positions = dict(zip(msg.name, msg.position, strict=True))
    return np.array([positions[n] for n in ARM.joint_names])


def test_parameters_are_the_files_and_a_bad_one_stops_the_node(launch, ros,
                                                               tmp_path: Path) -> None:
    content = yaml.safe_load(PARAMS_FILE.read_text())
    content["push_executor"]["ros__parameters"]["goal_tolerance"] = 0.02
    params_file = tmp_path / "params.yaml"
    params_file.write_text(yaml.safe_dump(content))
    proc = launch("push_executor", "--ros-args", "--params-file", str(params_file))
    client = ActionClient(ros.node, ExecutePush, "/sqpd/execute_push")
    assert ros.spin_until(client.server_is_ready, 60.0), proc.log()
    declared = _cell_parameters(ros, "push_executor")
    expected = content["push_executor"]["ros__parameters"]
    assert set(declared) == set(expected), "sqpd_params.yaml and the node's parameters differ"
    assert _values(declared) == expected
    _check_descriptors(declared)
    assert list(expected["home_joints"]) == list(DEFAULT_CAPTURE_JOINTS)
    for override, name in (("arm_id:=ur5", "arm_id"),
                           ("home_joints:=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "home_joints")):
        bad = launch("push_executor", "--ros-args", "-p", override)
        assert bad.wait(60.0) == EXIT_BAD_PARAMETER, bad.log()
        assert f"parameter '{name}' = " in bad.log() and "refused; allowed: " in bad.log()
        assert not any(sign in bad.log() for sign in UNCLEAN), bad.log()
