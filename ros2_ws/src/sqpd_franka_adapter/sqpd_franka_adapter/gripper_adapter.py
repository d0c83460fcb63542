"""The cell's gripper action (sqpd_interfaces/action/MoveGripper) on the real Franka Hand.

push_executor speaks MoveGripper, the simulated gripper's action, because franka_msgs is not on
pip machines. On the real cell this node serves it (``action``, default /sqpd/gripper/move) and
forwards every goal to franka_gripper (franka_ros2's gripper node, ``gripper`` = its name,
default /franka_gripper):

* ``force == 0`` -> ``<gripper>/move`` (franka_msgs/action/Move: width, speed);
* ``force > 0``  -> ``<gripper>/grasp`` (franka_msgs/action/Grasp: width, speed, force,
  epsilon inner = outer = ``tolerance``, 0 meaning sqpd_ros.sim_gripper.DEFAULT_TOLERANCE).

Semantics, as MoveGripper.action states them: a goal franka_gripper would refuse (width outside
[0, ``max_width``], speed outside (0, ``max_speed``], negative force or tolerance, non-finite
numbers) is rejected (the same check as the simulated gripper's); franka_gripper's success
succeeds the goal, its failure (blocked fingers, nothing grasped, a libfranka error) aborts it
with franka_gripper's error text; a cancel is forwarded (franka_gripper stops the fingers) and
ends CANCELED; a newer goal preempts the running one (its franka goal is canceled, it ends
ABORTED) and is sent once that one is over, so franka_gripper never runs two commands. Feedback
is franka_gripper's ``current_width``; the result's ``width`` is the opening measured on
``<gripper>/joint_states`` (the sum of the two finger positions) after the end, or the last one
seen if none comes within ``width_timeout``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial

from action_msgs.msg import GoalStatus
from franka_msgs.action import Grasp, Move
from franka_msgs.msg import GraspEpsilon
from rclpy.action import ActionClient, ActionServer, CancelResponse, GoalResponse
from rclpy.action.client import ClientGoalHandle
from rclpy.action.server import ServerGoalHandle
from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import JointState

from sqpd_core.planning.gripper import GripperModel
from sqpd_interfaces.action import MoveGripper
from sqpd_ros.refusal_log import RefusalLog
from sqpd_ros.runner import ParameterError, declare, run_node
from sqpd_ros.sim_gripper import DEFAULT_TOLERANCE, Outcome, goal_error

#: Why a preempted goal aborted (the simulated gripper's words).
PREEMPTED = "preempted by a newer goal"


@dataclass
class _Goal:
    """One MoveGripper goal while it runs."""

    handle: ServerGoalHandle
    franka: ClientGoalHandle | None = None  # its franka_gripper goal, once accepted
    preempted: bool = False
    over: Future = field(default_factory=Future)  # done when its franka goal is over


class GripperAdapter(Node):
    """Serves MoveGripper through franka_gripper's move and grasp (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__("gripper_adapter")
        param = partial(declare, self)
        action = param("action", "/sqpd/gripper/move", "MoveGripper action this node serves "
                       "(push_executor's gripper_action)", constraints="a non-empty name")
        self._gripper = param("gripper", "/franka_gripper", "franka_gripper node: its "
                              "<gripper>/move, <gripper>/grasp actions and "
                              "<gripper>/joint_states topic", constraints="a non-empty name")
        self._max_width = param("max_width", GripperModel.max_width, "widest opening a goal "
                                "may ask for [m] (the Franka Hand's stroke)", bounds=(0.001, 0.2))
        self._max_speed = param("max_speed", 0.1, "fastest opening rate a goal may ask for "
                                "[m/s] (each Franka Hand finger moves at most 0.05 m/s)",
                                bounds=(0.001, 1.0))
        self._width_timeout = param("width_timeout", 0.5, "longest wait after a goal's end for "
                                    "a finger joint state giving the final opening [s]",
                                    bounds=(0.0, 10.0))
        log_period = param("refusal_log_period", 5.0, "a refusal reason is logged at most once "
                           "per this period, per kind of reason [s]", bounds=(0.0, 3600.0))
        for name, value in (("action", action), ("gripper", self._gripper)):
            if not value:
                raise ParameterError(self, name, value, "a non-empty name")
        self._refusals = RefusalLog(self.get_logger(), log_period)
        self._move = ActionClient(self, Move, f"{self._gripper}/move")
        self._grasp = ActionClient(self, Grasp, f"{self._gripper}/grasp")
        self._width = math.nan  # last measured opening [m]
        self._waiters: list[Future] = []  # futures of results waiting for a measured opening
        self._goals: dict[bytes, _Goal] = {}  # running goals by goal id
        self._active: _Goal | None = None  # the newest goal
        self.create_subscription(JointState, f"{self._gripper}/joint_states",
                                 self._on_fingers, 10)
        self._server = ActionServer(self, MoveGripper, action, self._execute,
                                    goal_callback=self._on_goal,
                                    cancel_callback=self._on_cancel)
        self.get_logger().info(
            f"serving {action} on {self._gripper}/move and {self._gripper}/grasp; max_width "
            f"{self._max_width} m, max_speed {self._max_speed} m/s, width_timeout "
            f"{self._width_timeout} s")

    # ------------------------------------------------------------------------ callbacks
    def _on_fingers(self, msg: JointState) -> None:
        """The opening = the sum of the two finger positions (franka_gripper: width / 2 each)."""
        positions = list(msg.position)
        if len(positions) != 2 or not all(map(math.isfinite, positions)):
            self._refusals.log("joint_states", f"refused {self._gripper}/joint_states: expected "
                               f"2 finite finger positions, got {positions}")
            return
        self._width = positions[0] + positions[1]
        waiters, self._waiters = self._waiters, []
        for waiter in waiters:
            if not waiter.done():
                waiter.set_result(self._width)

    def _on_goal(self, goal: MoveGripper.Goal) -> GoalResponse:
        error = goal_error(goal.width, goal.speed, goal.force, goal.tolerance, self._max_width,
                           self._max_speed)
        if error:
            self._refusals.log("goal", f"rejected gripper goal: {error}")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_cancel(self, handle: ServerGoalHandle) -> CancelResponse:
        goal = self._goals.get(bytes(handle.goal_id.uuid))
        if goal is not None and goal.franka is not None:
            goal.franka.cancel_goal_async()
        return CancelResponse.ACCEPT

    async def _execute(self, handle: ServerGoalHandle) -> MoveGripper.Result:
        goal = _Goal(handle)
        key = bytes(handle.goal_id.uuid)
        self._goals[key] = goal
        previous, self._active = self._active, goal
        try:
            if previous is not None and not previous.over.done():
                previous.preempted = True
                if previous.franka is not None:
                    previous.franka.cancel_goal_async()
                await previous.over
            outcome, message = await self._forward(goal)
        finally:
            goal.over.set_result(True)
            del self._goals[key]
        width = await self._measured_width()
        {Outcome.SUCCEEDED: handle.succeed, Outcome.ABORTED: handle.abort,
         Outcome.CANCELED: handle.canceled}[outcome]()
        return MoveGripper.Result(success=outcome is Outcome.SUCCEEDED, message=message,
                                  width=width)

    # ------------------------------------------------------------------------ forwarding
    async def _forward(self, goal: _Goal) -> tuple[Outcome, str]:
        """Run ``goal`` as a franka_gripper move or grasp: its outcome and message."""
        request = goal.handle.request
        grasp = request.force > 0.0
        kind, client = ("grasp", self._grasp) if grasp else ("move", self._move)
        if goal.preempted:
            return Outcome.ABORTED, PREEMPTED
        if goal.handle.is_cancel_requested:
            return Outcome.CANCELED, "canceled"
        if not client.server_is_ready():
            return Outcome.ABORTED, f"franka_gripper action {self._gripper}/{kind} is not available"
        if grasp:
            tolerance = request.tolerance or DEFAULT_TOLERANCE
            franka_goal = Grasp.Goal(width=request.width, speed=request.speed,
                                     force=request.force,
                                     epsilon=GraspEpsilon(inner=tolerance, outer=tolerance))
        else:
            franka_goal = Move.Goal(width=request.width, speed=request.speed)

        def feedback(message) -> None:
            goal.handle.publish_feedback(MoveGripper.Feedback(
                width=float(message.feedback.current_width)))

        sent = await client.send_goal_async(franka_goal, feedback_callback=feedback)
        if not sent.accepted:
            return Outcome.ABORTED, f"franka_gripper rejected the {kind} goal"
        goal.franka = sent
        if goal.preempted or goal.handle.is_cancel_requested:
            sent.cancel_goal_async()
        response = await sent.get_result_async()
        if response.status == GoalStatus.STATUS_SUCCEEDED:
            return Outcome.SUCCEEDED, ""
        if goal.preempted:
            return Outcome.ABORTED, PREEMPTED
        if response.status == GoalStatus.STATUS_CANCELED and goal.handle.is_cancel_requested:
            return Outcome.CANCELED, "canceled"
        error = response.result.error or f"status {response.status}"
        return Outcome.ABORTED, f"franka_gripper {kind} failed: {error}"

    async def _measured_width(self) -> float:
        """The opening of the next finger joint state, or the last one seen [m] (NaN if none)
        when none comes within ``width_timeout``."""
        waiter = Future()
        self._waiters.append(waiter)

        def expire() -> None:
            if not waiter.done():
                waiter.set_result(self._width)

        timer = self.create_timer(self._width_timeout, expire)
        try:
            return float(await waiter)
        finally:
            self.destroy_timer(timer)


def main(args: list[str] | None = None) -> None:
    run_node(GripperAdapter, args)


if __name__ == "__main__":
    main()
