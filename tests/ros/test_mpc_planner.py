"""mpc_planner over real Fast DDS: malformed RunTask goals are refused with a reason; a
singulation task runs closed-loop through the whole graph (sim_bridge on sim time, perception,
dynamics_server, push_executor, mpc_planner, every node its own process) for a step with
feedback and ends with its reason; a cancel during a push ends the run as canceled.

Every wait is on an event (a server appearing, a feedback, a result) with a timeout.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import Point
from rclpy.action import ActionClient

from sqpd_interfaces.action import ExecutePush, RunTask
from sqpd_interfaces.srv import ResetScene
from sqpd_ros.conversions import superquadric_arrays

pytestmark = [pytest.mark.ros, pytest.mark.sim]

PARAMS_FILE = (Path(__file__).resolve().parents[2] / "ros2_ws" / "src" / "sqpd_bringup"
               / "config" / "sqpd_params.yaml")
SIM = ("-p", "use_sim_time:=true")
#: Reasons a run may end with (RunTask.Result.reason).
REASONS = {"done", "max_steps", "no_valid_push", "perception_timeout", "dynamics_unavailable",
           "execution_failed", "object_count_changed", "object_left_workspace", "no_objects",
           "target_not_found"}


def _send(ros, client: ActionClient, goal: RunTask.Goal, feedback: list | None = None):
    on_feedback = None if feedback is None else (lambda msg: feedback.append(msg.feedback))
    sent = client.send_goal_async(goal, feedback_callback=on_feedback)
    assert ros.spin_until(sent.done, 30.0), "no goal response"
    assert sent.result().accepted
    return sent.result()


def _result(ros, handle, timeout: float):
    future = handle.get_result_async()
    assert ros.spin_until(future.done, timeout), "no result"
    return future.result()


def test_malformed_goals_are_refused_with_a_reason(launch, ros) -> None:
    proc = launch("mpc_planner", "--ros-args", "-p", "planner:=random")
    client = ActionClient(ros.node, RunTask, "/sqpd/run_task")
    assert ros.spin_until(client.server_is_ready, 60.0), proc.log()
    declared = {name: value for name, (value, _) in ros.parameters("mpc_planner").items()
                if name not in ros.node.get_parameters_by_prefix("")}
    expected = yaml.safe_load(PARAMS_FILE.read_text())["mpc_planner"]["ros__parameters"]
    assert declared == {**expected, "planner": "random"}, (
        "sqpd_params.yaml lists every parameter at its default")
    bad = [(RunTask.Goal(task="stack"), "task 'stack' unknown"),
           (RunTask.Goal(task="moving", goal_positions=[Point(x=math.nan, y=0.0)]),
            "must be finite"),
           (RunTask.Goal(task="moving", goal_positions=[Point(x=0.4, y=0.0)],
                         target_ids=[0, 1]), "2 target_ids for 1 goal positions"),
           (RunTask.Goal(task="singulation", max_steps=100000), "exceeds the planner's limit"),
           (RunTask.Goal(task="grasping_large", target_ids=[0],
                         target_positions=[Point(x=0.4, y=0.0)]), "not both")]
    for goal, words in bad:
        answer = _result(ros, _send(ros, client, goal), 30.0)
        assert answer.status == GoalStatus.STATUS_ABORTED
        assert answer.result.reason == "invalid_goal" and words in answer.result.message, (
            answer.result)
        assert not answer.result.success and answer.result.steps == 0
    assert proc.alive() and "Traceback" not in proc.log()


def _close_pair_seed(ros, reset) -> int:
    """A seed whose two known objects are < 15 cm apart: singulation does not hold yet."""
    for seed in range(20):
        response = ros.call(reset, ResetScene.Request(object_set="known", num_objects=2,
                                                      seed=seed), timeout=120.0)
        if response.success:
            xy = superquadric_arrays(response.objects)["positions"][:, :2]
            if np.linalg.norm(xy[0] - xy[1]) < 0.15:
                return seed
    pytest.fail("no seed in 0..19 drops two objects closer than 15 cm")


def test_singulation_runs_closed_loop_and_cancels(launch, ros) -> None:
    nodes = [launch("sim_bridge", "--ros-args", *SIM, "-p", "num_objects:=2",
                    "-p", "real_time_factor:=0.0"),
             *(launch(name, "--ros-args", *SIM) for name in
               ("cloud_preprocessor", "segmentation", "recognition", "push_executor")),
             launch("dynamics_server", "--ros-args", *SIM, "-p", "num_threads:=1"),
             launch("mpc_planner", "--ros-args", *SIM)]

    def logs() -> str:
        return "".join(node.log() for node in nodes)

    reset = ros.node.create_client(ResetScene, "/sim/reset_scene")
    client = ActionClient(ros.node, RunTask, "/sqpd/run_task")
    assert ros.spin_until(lambda: reset.service_is_ready() and client.server_is_ready(),
                          90.0), logs()
    seed = _close_pair_seed(ros, reset)

    feedback: list = []
    goal = RunTask.Goal(task="singulation", max_steps=1, num_samples=20)
    answer = _result(ros, _send(ros, client, goal, feedback), 300.0)
    ros.spin_until(lambda: False, 0.5)  # a feedback that trails the result
    result = answer.result
    assert result.reason in REASONS and result.steps <= 1, (result, logs())
    # One push went through the whole loop (observe, plan, execute, feedback); what ended the
    # run after it is the task's business (done, the step limit, or e.g. two objects pushed
    # together that segmentation then sees as one: object_count_changed).
    assert result.steps == 1 and len(feedback) == 1, (result, logs())
    fb = feedback[0]
    assert fb.step == 0 and len(fb.observed_objects) == 2 == len(fb.predicted_objects)
    assert math.isfinite(fb.best_cost) and fb.chosen_push.distance == pytest.approx(0.10)
    assert fb.plan_ms > 0 and fb.prediction_ms > 0 and fb.execution_ms > 0
    assert fb.perception_ms > 0 and fb.collision_ms > 0
    assert answer.status == (GoalStatus.STATUS_SUCCEEDED if result.reason == "done"
                             else GoalStatus.STATUS_ABORTED)
    assert result.success == (result.reason == "done")

    # Cancel while the push executes: the run ends canceled, the push goal with it.
    assert ros.call(reset, ResetScene.Request(object_set="known", num_objects=2, seed=seed),
                    timeout=120.0).success
    pushing: list = []
    ros.node.create_subscription(ExecutePush.Impl.FeedbackMessage,
                                 "/sqpd/execute_push/_action/feedback", pushing.append, 10)
    handle = _send(ros, client, RunTask.Goal(task="singulation", num_samples=20))
    assert ros.spin_until(lambda: pushing, 300.0), logs()
    cancel = handle.cancel_goal_async()
    assert ros.spin_until(cancel.done, 30.0)
    answer = _result(ros, handle, 120.0)
    assert answer.status == GoalStatus.STATUS_CANCELED, (answer.result, logs())
    assert answer.result.reason == "canceled" and not answer.result.success
    assert all(node.alive() for node in nodes), logs()
    assert "Traceback" not in logs()
