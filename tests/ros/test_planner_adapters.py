"""The mpc_planner's ROS-free parts, in process (no rclpy.init): the PredictPush adapter is a
faithful DynamicsModel for plan_push (same plan as the model called directly, one request per
horizon-1 step, clean failures), RunTask goals become the right core tasks, and objects keep
their identity across observations."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import Point

from sqpd_core.cell import CellGeometry
from sqpd_core.dynamics import create_backend, flat_poses, parse_request, rollout
from sqpd_core.dynamics.features import shape_class_from_exponents
from sqpd_core.dynamics.interface import ObjectSet, PushBatch
from sqpd_core.geometry import se2_pose
from sqpd_core.planning.costs import Task, TaskKind
from sqpd_core.planning.grasp import GraspConfig, GraspPlanner
from sqpd_core.planning.gripper import Scene
from sqpd_core.planning.mpc import MPCConfig, plan_push
from sqpd_interfaces.action import RunTask
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.conversions import superquadric_arrays
from sqpd_ros.service_dynamics import DynamicsUnavailableError, ServiceDynamics
from sqpd_ros.task_goal import (
    GoalError,
    GoalLimits,
    TargetNotFoundError,
    associate,
    build_task,
    parse_goal,
)

CELL = CellGeometry()


@pytest.fixture(scope="module")
def sqpdnet():
    return create_backend("sqpdnet", precision="float32", num_threads=1)


def _scene() -> ObjectSet:
    """Two boxes and a cylinder close together on the table (base frame)."""
    poses = se2_pose(np.array([0.38, 0.43, 0.40]), np.array([-0.03, 0.02, 0.07]),
                     np.array([0.3, -0.5, 0.0]))
    sizes = np.array([[0.03, 0.04, 0.03], [0.025, 0.025, 0.04], [0.03, 0.03, 0.05]])
    poses[:, 2, 3] = CELL.table_z + sizes[:, 2]
    return ObjectSet(poses, sizes, np.full(3, 0.2), np.array([0.2, 0.2, 1.0]), CELL.table_z)


class _Server:
    """Answers PredictPush as dynamics_server does (parse, rollout, flatten), in process."""

    def __init__(self, model) -> None:
        self.model = model
        self.requests: list[PredictPush.Request] = []

    def __call__(self, request: PredictPush.Request) -> PredictPush.Response:
        self.requests.append(request)
        a = superquadric_arrays(request.objects)
        parsed = parse_request(a["positions"], a["quaternions"], a["sizes"], a["e1"], a["e2"],
                               request.action_frame, request.horizon,
                               np.asarray(request.actions), table_z=CELL.table_z,
                               max_objects=16, max_rows=100000)
        poses = rollout(self.model, parsed)
        k, h, n = poses.shape[:3]
        return PredictPush.Response(success=True, num_sequences=k, horizon=h, num_objects=n,
                                    poses=flat_poses(poses).reshape(-1))


@pytest.mark.parametrize(("task", "horizon"), [(Task(TaskKind.SINGULATION), 1),
                                               (Task(TaskKind.GRASP_CLUTTER, target=2), 3)])
def test_the_adapter_plans_as_the_model_itself(sqpdnet, task: Task, horizon: int) -> None:
    scene = _scene()
    shape = shape_class_from_exponents(scene.e1, scene.e2)
    config = MPCConfig(num_sequences=40, horizon=horizon)
    grasp = GraspPlanner(GraspConfig()) if horizon > 1 else None
    direct = plan_push(sqpdnet, scene, shape, task, config, np.random.default_rng(3), grasp)
    server = _Server(sqpdnet)
    adapter = ServiceDynamics(server, scene)
    served = plan_push(adapter, scene, shape, task, config, np.random.default_rng(3), grasp)
    assert direct is not None and served is not None
    np.testing.assert_allclose(served.actions, direct.actions, atol=1e-6)
    np.testing.assert_allclose(served.costs, direct.costs, atol=1e-6)
    np.testing.assert_allclose(served.predicted, direct.predicted, atol=1e-5)
    k = len(direct.costs)
    if horizon == 1:  # every candidate of the step in one request
        assert adapter.calls == 1 and adapter.rows == k
        assert len(server.requests[0].actions) == 4 * k
    else:  # step h re-predicts the h earlier steps of each sequence
        assert adapter.calls >= horizon
        assert adapter.rows <= k * horizon * (horizon + 1) // 2
    assert adapter.elapsed_s > 0


def test_the_adapter_serves_the_rounds_of_the_stuck_rule(sqpdnet) -> None:
    """Interactive moving on eq. 16 alone (no staging term) with the only other cube 18 cm
    beside the target: no single push helps, plan_push plans the step again with longer
    sequences (another K), and the adapter answers every round as the model itself does."""
    poses = se2_pose(np.array([0.40, 0.40]), np.array([0.0, 0.18]), np.zeros(2))
    sizes = np.full((2, 3), 0.03)
    poses[:, 2, 3] = CELL.table_z + 0.03
    scene = ObjectSet(poses, sizes, np.full(2, 0.2), np.full(2, 0.2), CELL.table_z)
    task = Task(TaskKind.INTERACTIVE_MOVING, goals=((0.30, 0.0),), target=0, staging_weight=0)
    shape = np.zeros(2, dtype=np.int64)
    direct = plan_push(sqpdnet, scene, shape, task, MPCConfig(), np.random.default_rng(0))
    adapter = ServiceDynamics(_Server(sqpdnet), scene)
    served = plan_push(adapter, scene, shape, task, MPCConfig(), np.random.default_rng(0))
    assert direct is not None and served is not None and served.predicted.shape[0] > 1
    np.testing.assert_allclose(served.actions, direct.actions, atol=1e-6)
    np.testing.assert_allclose(served.predicted, direct.predicted, atol=1e-5)


def test_the_adapter_fails_cleanly(sqpdnet) -> None:
    scene = _scene()
    push_rows = np.array([[0.30, 0.0, CELL.table_z + 0.01, 0.0]])
    poses = scene.poses[None]

    def silent(_request):
        raise TimeoutError("no response from /sqpd/predict_push within 1 s (3 attempts)")

    def refusing(_request):
        return PredictPush.Response(success=False, message="objects[0].e1 is not finite")

    def short(request):
        answer = _Server(sqpdnet)(request)
        answer.poses = answer.poses[:-7]
        return answer

    push = PushBatch(start=push_rows[:, :3], yaw=push_rows[:, 3])
    for call, words in ((silent, "3 attempts"), (refusing, "e1 is not finite"),
                        (short, "answered K, H, N")):
        with pytest.raises(DynamicsUnavailableError, match=words):
            ServiceDynamics(call, scene).predict(poses, scene, push)
    adapter = ServiceDynamics(_Server(sqpdnet), scene)
    moved = scene.poses.copy()
    moved[0, 0, 3] += 0.01
    with pytest.raises(ValueError, match="did not predict"):
        adapter.predict(moved[None], scene, push)


def _goal(**fields) -> RunTask.Goal:
    return RunTask.Goal(**fields)


@pytest.mark.parametrize(("goal", "words"), [
    (_goal(task="stacking"), "task 'stacking' unknown"),
    (_goal(task="moving"), "at least one goal"),
    (_goal(task="moving", goal_positions=[Point(x=0.4, y=float("inf"))]), "must be finite"),
    (_goal(task="moving", goal_positions=[Point(x=0.9)]), "outside the workspace"),
    (_goal(task="moving", goal_positions=[Point(x=0.4)], target_ids=[0, 1]), "2 target_ids"),
    (_goal(task="singulation", goal_positions=[Point(x=0.4)]), "takes no goal_positions"),
    (_goal(task="singulation", target_ids=[1]), "takes no target_ids"),
    (_goal(task="singulation", tau=0.9), "tau must be in"),
    (_goal(task="interactive_moving"), "exactly one goal"),
    (_goal(task="grasping_large", target_ids=[1, 2]), "one target object"),
    (_goal(task="singulation", max_steps=101), "max_steps = 101 exceeds"),
    (_goal(task="singulation", num_samples=2001), "num_samples = 2001 exceeds"),
    (_goal(task="singulation", horizon=6), "horizon = 6 exceeds"),
    (_goal(task="moving", goal_positions=[Point(x=0.4), Point(x=0.5)], target_ids=[3, 3]),
     "repeat"),
    (_goal(task="singulation", target_positions=[Point(x=0.4)]), "takes no target_positions"),
    (_goal(task="moving", goal_positions=[Point(x=0.4)], target_positions=[Point(x=0.4)]),
     "takes no target_positions"),
    (_goal(task="grasping_large", target_positions=[Point(x=0.4), Point(x=0.5)]),
     "got 2 target_positions"),
    (_goal(task="grasping_clutter", target_ids=[1], target_positions=[Point(x=0.4)]),
     "not both"),
    (_goal(task="grasping_clutter", target_positions=[Point(x=0.4, y=float("nan"))]),
     "must be finite and inside"),
    (_goal(task="interactive_moving", goal_positions=[Point(x=0.3)],
           target_positions=[Point(x=0.9)]), "must be finite and inside"),
])
def test_malformed_goals_are_refused_with_a_reason(goal: RunTask.Goal, words: str) -> None:
    with pytest.raises(GoalError, match=words):
        parse_goal(goal, GoalLimits(), CELL)


def test_goals_become_core_tasks() -> None:
    ids = np.array([4, 7, 9])
    scene = _scene()
    spec = parse_goal(_goal(task="singulation"), GoalLimits(), CELL)
    assert (spec.max_steps, spec.num_samples, spec.tau) == (10, 100, 0.20)
    xy = scene.poses[:, :2, 3]
    task, order = build_task(spec, ids, xy, scene.sizes, scene.e2)
    assert task == Task(TaskKind.SINGULATION) and order.tolist() == [0, 1, 2]
    labelled = _goal(task="moving", goal_positions=[Point(x=0.3), Point(x=0.4), Point(x=0.5)],
                     target_ids=[9, 4, 7])
    task, order = build_task(parse_goal(labelled, GoalLimits(), CELL), ids, xy, scene.sizes,
                             scene.e2)
    assert task.labelled and order.tolist() == [2, 0, 1]  # goal i belongs to tracked object i
    with pytest.raises(GoalError, match="not among the observed ids"):
        build_task(parse_goal(_goal(task="grasping_large", target_ids=[5]), GoalLimits(), CELL),
                   ids, xy, scene.sizes, scene.e2)
    defaults = {"interactive_moving": int(np.argmin(np.prod(scene.sizes, axis=1))),
                "grasping_large": int(np.argmax(np.prod(scene.sizes, axis=1))),
                "grasping_clutter": 2}  # the only cylinder
    for name, target in defaults.items():
        points = [Point(x=0.3)] if name == "interactive_moving" else []
        spec = parse_goal(_goal(task=name, goal_positions=points), GoalLimits(), CELL)
        assert build_task(spec, ids, xy, scene.sizes, scene.e2)[0].target == target, name
    # By position: the object nearest it (a few cm off is recognition error), whatever the rule.
    near = _goal(task="grasping_clutter", target_positions=[Point(x=0.375, y=-0.01)])
    task, order = build_task(parse_goal(near, GoalLimits(), CELL), ids, xy, scene.sizes, scene.e2)
    assert task.target == 0 and order.tolist() == [0, 1, 2]
    far = _goal(task="grasping_clutter", target_positions=[Point(x=0.30, y=0.15)])
    with pytest.raises(TargetNotFoundError, match="no observed object within 0.05 m"):
        build_task(parse_goal(far, GoalLimits(), CELL), ids, xy, scene.sizes, scene.e2)


def test_association_keeps_identities_through_a_push() -> None:
    rng = np.random.default_rng(5)
    for _ in range(50):
        tracked = rng.uniform(-0.2, 0.2, size=(4, 2))
        if np.min(np.linalg.norm(tracked[:, None] - tracked[None], axis=-1)
                  + np.eye(4)) < 0.07:
            continue  # the scenes of the cell keep objects >= 7 cm apart
        moved = tracked + rng.normal(0.0, 0.01, size=(4, 2))  # prediction errors of ~1 cm
        shuffle = rng.permutation(4)
        order = associate(moved[shuffle], tracked)
        np.testing.assert_array_equal(shuffle[order], np.arange(4))
    with pytest.raises(ValueError, match="3 observed objects for 4 tracked"):
        associate(np.zeros((3, 2)), np.zeros((4, 2)))


def test_a_task_with_a_target_follows_it_through_a_changed_object_count() -> None:
    """Grasping tracks objects A, B (the target, a 6 cm cylinder) and C. Segmentation then splits
    C in two: the run goes on with the target found by position and size, the other objects in
    observed order; a B merged with C (too large) or 6 cm off where it was expected is not
    taken, and a task that needs every identity (moving with target_ids) waits. With the count
    back, the Hungarian association keeps the target's index."""
    from sqpd_ros.mpc_planner import _Tracked

    xy = np.array([[0.35, 0.0], [0.45, 0.02], [0.45, -0.12]])
    sizes = np.array([[0.03, 0.04, 0.03], [0.03, 0.03, 0.05], [0.05, 0.02, 0.04]])
    tracked = _Tracked(Task(TaskKind.GRASP_CLUTTER, target=1), 3, xy.copy(), sizes[1], 1)
    split_xy = np.array([[0.45, -0.09], [0.351, 0.004], [0.45, -0.15], [0.457, 0.018]])
    split_sizes = np.array([[0.05, 0.02, 0.02], sizes[0], [0.05, 0.02, 0.02],
                            [0.031, 0.029, 0.052]])  # B recognised a few mm off
    order, target = tracked.match(split_xy, split_sizes)
    assert order.tolist() == [0, 1, 2, 3] and target == 3
    tracked.reference_xy, tracked.target = split_xy, target
    assert tracked.step_task.target == 3 and tracked.task.target == 1
    merged = np.array([[0.35, 0.0], [0.45, -0.05]]), np.array([sizes[0], [0.05, 0.03, 0.09]])
    assert tracked.match(*merged) is None  # B merged with C: sizes off by 4 cm
    far = np.array([[0.35, 0.0], [0.457, 0.078], [0.45, -0.12]])  # B 6 cm off, C whole again
    assert tracked.match(far, np.array([sizes[0], split_sizes[3], sizes[2]])) is None
    order, target = tracked.match(xy[[2, 1, 0, 2]] + [[0, 0.03], [0, 0], [0, 0], [0, -0.03]],
                                  split_sizes[[0, 3, 1, 2]])  # the same 4, in another order
    assert order.tolist() == [0, 2, 3, 1] and target == 3  # tracked 3 (B) is observed 1
    labelled = _Tracked(Task(TaskKind.MOVING, goals=((0.4, 0.0),) * 3, labelled=True), 3, xy,
                        sizes[0], 0)
    assert labelled.match(split_xy, split_sizes) is None
    singulation = _Tracked(Task(TaskKind.SINGULATION), 3, xy, sizes[0], 0)
    assert singulation.match(split_xy, split_sizes)[0].tolist() == [0, 1, 2, 3]


def test_trials_name_the_target_the_scene_rule_checked() -> None:
    """Grasping in clutter, two true cylinders (e2 = 1 both: the shape rule picks the first, true
    index 0, and the scene rule checked that one). Recognition lists the objects in another
    order and sees the second cylinder (true index 2) as the more cylinder-like, so the rule on
    the recognised shapes would take it; the trial's goal names true object 0 by its centre and
    the planner takes the recognised object there. Moving and singulation name no target."""
    from sqpd_interfaces.msg import Superquadric
    from sqpd_ros.task_trials import TrialConfig, _goal, _Truth

    true = se2_pose(np.array([0.35, 0.45, 0.50]), np.array([0.0, 0.1, -0.1]), np.zeros(3))
    sizes = np.array([[0.03, 0.03, 0.05], [0.03, 0.04, 0.03], [0.03, 0.03, 0.06]])
    truth = _Truth(sizes, np.full(3, 0.2), np.array([1.0, 0.2, 1.0]),
                   Task(TaskKind.GRASP_CLUTTER, target=0))
    observed = []
    for k, (i, e2) in enumerate([(2, 0.97), (1, 0.21), (0, 0.93)]):  # recognised order
        m = Superquadric(id=k, size=sizes[i].tolist(), e1=0.2, e2=e2)
        m.pose.position.x = float(true[i, 0, 3]) + 0.004  # a few mm of recognition error
        m.pose.position.y = float(true[i, 1, 3]) - 0.003
        m.pose.orientation.w = 1.0
        observed.append(m)
    goal = _goal(TrialConfig(task="grasping_clutter"), truth, true)
    assert [(p.x, p.y) for p in goal.target_positions] == [(0.35, 0.0)]
    a = superquadric_arrays(observed)
    task, _ = build_task(parse_goal(goal, GoalLimits(), CELL), a["ids"], a["positions"][:, :2],
                         a["sizes"], a["e2"])
    assert task.target == 2  # the recognised object at true object 0, not the rule's pick (0)
    for name, task in (("singulation", Task(TaskKind.SINGULATION)),
                       ("moving", Task(TaskKind.MOVING, goals=((0.4, -0.1),)))):
        goal = _goal(TrialConfig(task=name), _Truth(sizes, truth.e1, truth.e2, task), true)
        assert not goal.target_positions


def test_the_report_counts_successes_and_their_steps() -> None:
    """Three grasping trials, two successes (3 and 1 pushes) and a failure: the report counts
    them and averages the steps of the successes apart."""
    from sqpd_ros.task_trials import STEP_TIMES, TrialConfig, summarize

    step = {**dict.fromkeys(STEP_TIMES, 10.0), "perception_error_cm": 0.5,
            "prediction_error_cm": 1.0}
    records = [{"success": success, "steps": steps,
                "failure": None if success else "max_steps", "reason": "done",
                "wall_s": 30.0, "real_time_factor": 2.0, "step_records": [step] * steps}
               for success, steps in [(True, 3), (True, 1), (False, 10)]]
    report = summarize(TrialConfig(task="grasping_clutter"), records)
    assert (report["successes"], report["success_rate"]) == (2, 2 / 3)
    assert (report["mean_steps"], report["mean_steps_successful"]) == (14 / 3, 2.0)
    assert report["failures"] == {"max_steps": 1}


def test_grasping_trials_draw_targets_that_pushes_can_free() -> None:
    """A grasping trial's scene is kept only where its target, alone, has an executable grasp:
    a 6 cm cylinder walled in by four 10 cm boxes is (the task does not hold yet, pushes can
    free it); a cylinder 8.8 cm across and 16 cm tall, too wide and too tall for the 7 cm hand,
    is not, wherever it stands. Tasks without grasps are always solvable."""
    from sqpd_ros.task_trials import _solvable, _Truth

    planner = GraspPlanner(GraspConfig())
    poses = se2_pose(np.array([0.40, 0.455, 0.40, 0.345, 0.40]),
                     np.array([0.0, 0.0, 0.055, 0.0, -0.055]), np.zeros(5))
    wall_x, wall_y = (0.02, 0.03, 0.05), (0.03, 0.02, 0.05)
    sizes = np.array([(0.03, 0.03, 0.05), wall_x, wall_y, wall_x, wall_y])
    poses[:, 2, 3] = CELL.table_z + sizes[:, 2]
    e1, e2 = np.full(5, 0.2), np.array([1.0, 0.2, 0.2, 0.2, 0.2])
    truth = _Truth(sizes, e1, e2, Task(TaskKind.GRASP_CLUTTER, target=0))
    scene = Scene(poses[None], sizes, e1, e2, CELL.table_z)
    assert planner.terminal_cost(scene, 0, executable=True)[0] == 1.0  # blocked in the scene
    assert _solvable(truth, poses, CELL, planner)
    wide = sizes.copy()
    wide[0] = (0.044, 0.044, 0.08)
    poses[0, 2, 3] = CELL.table_z + 0.08
    assert not _solvable(_Truth(wide, e1, e2, truth.task), poses, CELL, planner)
    assert _solvable(_Truth(sizes, e1, e2, Task(TaskKind.SINGULATION)), poses, CELL, None)
    with pytest.raises(ValueError, match="needs a GraspPlanner"):
        _solvable(truth, poses, CELL, None)


def test_grasping_trials_are_judged_before_the_grasp_and_on_the_lift() -> None:
    """A grasping trial is judged on the true state after the last push (a valid, executable
    grasp of the true target there) and on the executed grasp having lifted the target by
    MIN_LIFT: a 6 cm cylinder standing free and lifted 9 cm is a success although the lifted
    state, judged as a scene, may have no grasp; lifted 1 cm it is ``not_lifted``; walled in by
    four boxes, where the checks find no grasp, the planner's ``done`` was on perception only
    unless its executed grasp lifted the target and left the walls where they stood (by
    GRASP_UNDISTURBED): then that grasp was a valid one."""
    from sqpd_ros.task_trials import GRASP_UNDISTURBED, MIN_LIFT, _judge, _Truth

    planner = GraspPlanner(GraspConfig())
    sizes = np.array([(0.03, 0.03, 0.05), (0.02, 0.03, 0.05), (0.03, 0.02, 0.05),
                      (0.02, 0.03, 0.05), (0.03, 0.02, 0.05)])
    e1, e2 = np.full(5, 0.2), np.array([1.0, 0.2, 0.2, 0.2, 0.2])
    truth = _Truth(sizes, e1, e2, Task(TaskKind.GRASP_CLUTTER, target=0))

    def scene(wall: float) -> np.ndarray:
        poses = se2_pose(np.array([0.40, 0.40 + wall, 0.40, 0.40 - wall, 0.40]),
                         np.array([0.0, 0.0, wall, 0.0, -wall]), np.zeros(5))
        poses[:, 2, 3] = CELL.table_z + sizes[:, 2]
        return poses

    def lifted(poses: np.ndarray, dz: float) -> np.ndarray:
        out = poses.copy()
        out[0, 2, 3] += dz
        return out

    free, walled = scene(0.15), scene(0.055)
    failure, holds, lift = _judge(truth, "done", free, lifted(free, 0.09), CELL, planner)
    assert (failure, holds) == (None, True) and lift == pytest.approx(0.09)
    assert abs(MIN_LIFT - 0.05) < 1e-12
    assert _judge(truth, "done", free, lifted(free, 0.01), CELL, planner)[:2] == ("not_lifted",
                                                                                   True)
    assert not _judge(truth, "max_steps", walled, walled, CELL, planner)[1]  # no grasp found
    assert _judge(truth, "done", walled, lifted(walled, 0.09), CELL, planner)[:2] == (None, True)
    shoved = lifted(walled, 0.09)
    shoved[1, 0, 3] += 1.5 * GRASP_UNDISTURBED  # the grasp pushed a wall aside
    assert _judge(truth, "done", walled, shoved, CELL, planner)[:2] == (
        "done_on_perception_only", False)
    shoved[1, 0, 3] -= GRASP_UNDISTURBED  # by under GRASP_UNDISTURBED: undisturbed
    assert _judge(truth, "done", walled, shoved, CELL, planner)[0] is None
    assert _judge(truth, "done", walled, lifted(walled, 0.01), CELL, planner)[:2] == (
        "done_on_perception_only", False)
    assert _judge(truth, "max_steps", free, free, CELL, planner)[0] == "max_steps"
    off = free.copy()
    off[1, 2, 3] = CELL.table_z - 0.2  # a neighbour fell off the table
    assert _judge(truth, "done", free, lifted(off, 0.09), CELL, planner)[0] == "fell_off"
    moving = _Truth(sizes, e1, e2, Task(TaskKind.SINGULATION))
    assert _judge(moving, "done", walled, free, CELL, None)[2] is None  # no lift without a grasp


def test_trial_goals_carry_the_horizon_and_bad_settings_are_refused() -> None:
    """``sqpd task --horizon H`` reaches RunTask.horizon (0 = the task's); a negative horizon is
    refused before anything starts."""
    from sqpd_ros.task_trials import MOVING_GOALS, TrialConfig, _goal, _Truth

    scene = _scene()
    truth = _Truth(scene.sizes, scene.e1, scene.e2, Task(TaskKind.MOVING, goals=MOVING_GOALS))
    assert _goal(TrialConfig(task="moving"), truth, scene.poses).horizon == 0
    goal = _goal(TrialConfig(task="moving", horizon=2, num_samples=300), truth, scene.poses)
    assert (goal.horizon, goal.num_samples, len(goal.goal_positions)) == (2, 300, 3)
    assert parse_goal(goal, GoalLimits(), CELL).horizon == 2
    with pytest.raises(ValueError, match="horizon must be >= 0"):
        TrialConfig(task="moving", horizon=-1)
