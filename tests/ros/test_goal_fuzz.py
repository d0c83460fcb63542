"""Hypothesis fuzzing of the RunTask, ExecutePush and ExecuteGrasp goal checks (issue 12,
item 1): the functions mpc_planner and push_executor run on every goal before anything else.

Any goal must either be refused with the check's own error / reason (a GoalError, a non-empty
string), or be accepted with values that satisfy every rule -- never another exception. The
nodes' handling of a refusal (abort with the reason, keep serving) is tested over DDS in
test_mpc_planner.py and test_push_executor.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import Point
from hypothesis import event, given, settings
from hypothesis import strategies as st

from sqpd_core.cell import CellGeometry
from sqpd_core.geometry import received_pose
from sqpd_core.planning.costs import TaskKind
from sqpd_core.planning.safety import SafetyConfig, SafetyEnvelope
from sqpd_interfaces.action import RunTask
from sqpd_ros.task_goal import MAX_TAU, TASK_KINDS, GoalError, GoalLimits, parse_goal

pytestmark = pytest.mark.ros

CELL = CellGeometry()
LIMITS = GoalLimits()
ENVELOPE = SafetyEnvelope(SafetyConfig())
(X0, X1), (Y0, Y1), (Z0, Z1) = CELL.workspace_bounds
TCP = ENVELOPE.config.gripper.tcp_offset  # the tool tip along hand z [m]
#: Examples per interface (the counts reported in the README).
RUN_TASK_GOALS = 1500
PUSH_GOALS = 1500
GRASP_GOALS = 1500

#: Any double, NaN and infinities included.
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1.0, 1.0))
uint32 = st.one_of(st.integers(0, 12), st.integers(0, 12), st.integers(0, 2**32 - 1))


def mostly(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Three times in four a value in [lo, hi] (so goals get past the first check), else any
    double."""
    inside = st.floats(lo, hi)
    return st.one_of(inside, inside, inside, numbers)


@st.composite
def run_task_goals(draw) -> RunTask.Goal:
    task = draw(st.one_of(st.sampled_from(list(TASK_KINDS)), st.sampled_from(list(TASK_KINDS)),
                          st.text(max_size=12)))
    points = draw(st.lists(st.tuples(mostly(X0, X1), mostly(Y0, Y1), mostly(0.0, 0.5)),
                           max_size=3))
    return RunTask.Goal(task=task, goal_positions=[Point(x=x, y=y, z=z) for x, y, z in points],
                        target_ids=draw(st.lists(uint32, max_size=4)),
                        target_positions=[Point(x=x, y=y) for x, y in draw(st.lists(
                            st.tuples(mostly(X0, X1), mostly(Y0, Y1)), max_size=2))],
                        tau=draw(mostly(0.0, 0.6)),
                        max_steps=draw(uint32), num_samples=draw(uint32), horizon=draw(uint32))


@settings(max_examples=RUN_TASK_GOALS, deadline=None, database=None)
@given(run_task_goals())
def test_run_task_goals_are_refused_or_within_every_rule(goal: RunTask.Goal) -> None:
    try:
        spec = parse_goal(goal, LIMITS, CELL)
    except GoalError as err:
        assert str(err)
        event("refused")
        return
    event("accepted")
    assert spec.kind is TASK_KINDS[goal.task]
    assert all(math.isfinite(v) and X0 <= x <= X1 and Y0 <= y <= Y1
               for x, y in spec.goals for v in (x, y))
    assert 1 <= spec.max_steps <= LIMITS.max_steps
    assert 1 <= spec.num_samples <= LIMITS.max_samples
    assert 0 <= spec.horizon <= LIMITS.max_horizon
    assert 0 < spec.tau <= MAX_TAU
    assert len(set(spec.target_ids)) == len(spec.target_ids)
    if spec.target_xy is not None:
        x, y = spec.target_xy
        assert math.isfinite(x) and X0 <= x <= X1 and math.isfinite(y) and Y0 <= y <= Y1
        assert not spec.target_ids and spec.kind not in (TaskKind.MOVING, TaskKind.SINGULATION)


@settings(max_examples=PUSH_GOALS, deadline=None, database=None)
@given(mostly(X0, X1), mostly(Y0, Y1), mostly(Z0, Z1), mostly(-4.0, 4.0), mostly(0.0, 0.12))
def test_push_goals_are_refused_or_within_the_envelope(x, y, z, yaw, distance) -> None:
    reason = ENVELOPE.push_goal_error(np.array([x, y, z]), yaw, distance)
    assert isinstance(reason, str)
    event("refused" if reason else "accepted")
    if not reason:
        assert all(math.isfinite(v) for v in (x, y, z, yaw, distance))
        assert X0 <= x <= X1 and Y0 <= y <= Y1 and Z0 <= z <= Z1
        assert 0 < distance <= ENVELOPE.config.max_push_distance


@settings(max_examples=GRASP_GOALS, deadline=None, database=None)
@given(st.tuples(mostly(X0, X1), mostly(Y0, Y1), mostly(Z0, Z1 + TCP)),
       st.one_of(st.tuples(numbers, numbers, numbers, numbers),
                 st.just((0.0, 0.0, 0.0, 1.0)), st.just((1.0, 0.0, 0.0, 0.0))),
       mostly(0.0, 0.09), mostly(0.0, 70.0), mostly(0.0, 0.2), mostly(0.0, 0.2))
def test_grasp_goals_are_refused_or_within_every_rule(position, quaternion, width, force,
                                                      approach, lift) -> None:
    reason = ENVELOPE.grasp_goal_error(np.array(position), np.array(quaternion), width, force,
                                       approach, lift)
    assert isinstance(reason, str)
    event("refused" if reason else "accepted")
    if not reason:
        values = (*position, *quaternion, width, force, approach, lift)
        assert all(math.isfinite(v) for v in values)
        assert abs(np.linalg.norm(quaternion) - 1.0) <= 1e-3
        hand = received_pose(np.array(position), np.array(quaternion))
        x, y, z = hand[:3, 3] + TCP * hand[:3, 2]  # the tool tip, the point grasped
        assert X0 <= x <= X1 and Y0 <= y <= Y1 and Z0 <= z <= Z1
        assert width > 0 and force > 0 and approach >= 0 and lift >= 0
