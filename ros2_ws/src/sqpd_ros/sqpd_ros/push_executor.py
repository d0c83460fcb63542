"""push_executor: runs pushes and grasps on the arm, behind the safety envelope.

Action servers ``/sqpd/execute_push`` (sqpd_interfaces/action/ExecutePush) and
``/sqpd/execute_grasp`` (ExecuteGrasp). Thin adapter: goal -> sqpd_core.planning.safety goal
check -> sqpd_core.planning.trajectory plan (seeded from the newest ``/joint_states``) ->
:class:`~sqpd_core.planning.safety.SafetyEnvelope` -> ``/<arm_id>_arm_controller/joint_trajectory``
(trajectory_msgs/JointTrajectory with joint_trajectory_controller semantics: all 7 joint names,
header stamp zero = start now, strictly increasing time_from_start, zero final velocity) and the
gripper on ``gripper_action`` (sqpd_interfaces/action/MoveGripper).

Refusals: every goal is accepted; one that cannot run is aborted at once, before anything is
sent, with the reason in the result's ``message`` (and one log line per kind of reason per
``refusal_log_period``): a malformed goal (non-finite numbers, a start or a grasp's tool tip
outside the workspace, a distance outside (0, max_push_distance], width / force out of range),
another goal still running (``busy``), no fresh ``/joint_states`` (older than
``max_joint_state_age``), no IK plan, a trajectory the envelope refuses, the gripper server
missing. The node keeps serving.

Execution: a push closes the gripper (a plain move to 0, if open), then sends one trajectory
(approach, descend, push, retreat, return to ``home_joints`` if ``return_home``). A grasp opens
the gripper to the goal's width, sends approach + descend, closes with the goal's force (a
franka_gripper-style grasp that succeeds when the fingers stop between ``min_hold_width`` and
the width), sends the lift; ``holding`` says whether the fingers are still that far apart after
the lift. A trajectory succeeds when its planned duration has passed and every arm joint is
within ``goal_tolerance`` of the final point; it fails ``timeout_margin`` after its duration.
Feedback (``progress``, ``phase``) comes from ``/joint_states``: the point of the trajectory
nearest the measured joints. A cancel sends a stop trajectory that holds the measured position
(the one trajectory not judged by the envelope: stopping is always allowed), waits for the arm
to come to rest and ends the goal CANCELED. When ``/joint_states`` fall silent during a motion
for longer than ``max_joint_state_age`` (a frozen driver, a lost link), the motion is judged
blind: the node sends a stop that holds where the trajectory has the arm at that moment (the
last measured position may lie behind it), aborts the goal with the reason and sends no more
motion until joint states are fresh again.

Every push whose motion started is published on ``/sqpd/executed_pushes``
(sqpd_interfaces/msg/ExecutedPush: start and end stamps, the push, its speed, the outcome) when
it ends: what ``sqpd record`` cuts a recording into push tuples by.

Time is the node clock (``use_sim_time`` makes it the simulation's /clock). Everything runs on
one single-threaded executor: the execute callbacks are coroutines that await futures set by
the joint-state callback, the timer and the gripper client, so joint states keep flowing while
a goal runs and no callback races another.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from builtin_interfaces.msg import Duration
from rclpy.action import ActionClient, ActionServer, CancelResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from sqpd_core.cell import DEFAULT_CAPTURE_JOINTS, CellGeometry
from sqpd_core.geometry import received_pose
from sqpd_core.kinematics import ARM_IDS, arm_model
from sqpd_core.planning.grasp import GraspConfig
from sqpd_core.planning.safety import SafetyConfig, SafetyEnvelope
from sqpd_core.planning.trajectory import (
    ArmTrajectory,
    GraspMotion,
    MotionConfig,
    MotionPlanner,
    PlanFailure,
)
from sqpd_interfaces.action import ExecuteGrasp, ExecutePush, MoveGripper
from sqpd_interfaces.msg import ExecutedPush
from sqpd_ros.refusal_log import RefusalLog
from sqpd_ros.runner import ParameterError, declare, run_node

#: Range of the table_z parameter [m] (as the other nodes').
TABLE_Z_BOUNDS = (-1.0, 1.5)
#: How often running motions are checked for timeout and cancel without a joint state [s].
WATCH_PERIOD_S = 0.05
_Result = ExecutePush.Result | ExecuteGrasp.Result


class _GoalError(Exception):  # noqa: N818 - a refusal, not a program error
    """A goal that cannot run: ``kind`` keys the refusal log, the text is the result message."""

    def __init__(self, kind: str, reason: str) -> None:
        super().__init__(reason)
        self.kind = kind


@dataclass
class _Motion:
    """A trajectory on its way: sent at ``sent`` (node clock, ns); ``done`` gets the outcome
    ``(state, message)`` with state ``succeeded``, ``aborted`` or ``canceled``."""

    trajectory: ArmTrajectory
    sent: int
    deadline: int
    done: Future
    feedback: Callable[[float, str], None] | None
    handle: ServerGoalHandle | None
    segment: int = 0
    last_feedback: int = field(default=-(10**18))


def _planned_position(trajectory: ArmTrajectory, t: float) -> np.ndarray:
    """(7,) joints [rad] the trajectory has at ``t`` [s] after its start (linear between its
    points, clamped to its ends)."""
    return np.array([np.interp(t, trajectory.times, trajectory.positions[:, j])
                     for j in range(trajectory.positions.shape[1])])


class PushExecutor(Node):
    """The two action servers, the joint-state watch and the trajectory publisher."""

    def __init__(self) -> None:
        super().__init__("push_executor")
        param = partial(declare, self)
        arm_id = param("arm_id", "panda", "Franka arm: joints <arm_id>_joint1..7, its limits, "
                       "topic /<arm_id>_arm_controller/joint_trajectory", choices=ARM_IDS)
        table_z = param("table_z", CellGeometry.table_z, "table top height in the base frame "
                        "[m]; measure it on the real cell", bounds=TABLE_Z_BOUNDS)
        self._tolerance = param("goal_tolerance", 0.01, "a trajectory has succeeded when every "
                                "arm joint is within this of its final point [rad]",
                                bounds=(1e-4, 0.5))
        self._margin = param("timeout_margin", 5.0, "a trajectory fails when not within "
                             "goal_tolerance this long after its planned duration [s, node "
                             "clock]", bounds=(0.1, 600.0))
        self._max_age = param("max_joint_state_age", 0.5, "no motion starts, and a running "
                              "one is stopped, when the newest /joint_states arrived longer ago "
                              "than this [s, node clock]",
                              bounds=(0.001, 60.0))
        gripper = param("gripper_action", "/sim/gripper/move", "MoveGripper action server of "
                        "the gripper (the sim's; on the real cell a franka_gripper adapter)",
                        constraints="a ROS action name")
        home = param("home_joints", [float(v) for v in DEFAULT_CAPTURE_JOINTS], "joints a push "
                     "returns to [rad] (the camera capture pose)",
                     constraints="7 finite joint angles within the arm's limits [rad]")
        self._return_home = param("return_home", True, "a push ends with a move back to "
                                  "home_joints")
        max_push = param("max_push_distance", CellGeometry.push_distance, "longest push "
                         "accepted [m]", bounds=(0.001, 0.5))
        self._gripper_speed = param("gripper_speed", 0.05, "finger speed of every gripper "
                                    "goal [m/s]", bounds=(0.001, 0.2))
        self._min_hold = param("min_hold_width", 0.005, "a grasp holds something when the "
                               "fingers stop at least this far apart [m]", bounds=(0.0, 0.05))
        self._feedback_period = param("feedback_period", 0.1, "shortest interval between two "
                                      "feedback messages of a goal [s, node clock]",
                                      bounds=(0.0, 10.0))
        push_speed = param("push_speed", MotionConfig.push_speed, "tool speed along the push "
                           "line [m/s] (quasi-static; the training data's speed)",
                           bounds=(0.005, 0.5))
        period = param("refusal_log_period", 5.0, "a refusal reason is logged at most once per "
                       "this period, per kind of reason [s]", bounds=(0.0, 3600.0))
        self._arm = arm_model(arm_id)
        self._home = _home_joints(self, home)
        self._planner = MotionPlanner(MotionConfig(arm_id=arm_id, push_speed=push_speed))
        self._push_speed = push_speed
        self._envelope = SafetyEnvelope(SafetyConfig(arm_id=arm_id,
                                                     cell=CellGeometry(table_z=table_z),
                                                     max_push_distance=max_push))
        self._grasp_defaults = (GraspConfig().approach_distance, MotionConfig().lift_height)
        self._fingers = (f"{arm_id}_finger_joint1", f"{arm_id}_finger_joint2")
        self._refusals = RefusalLog(self.get_logger(), period)
        self._state: tuple[np.ndarray, float | None, int] | None = None  # q, width, received
        self._motion: _Motion | None = None
        self._busy = False
        self._publisher = self.create_publisher(
            JointTrajectory, f"/{arm_id}_arm_controller/joint_trajectory", 10)
        self._executed = self.create_publisher(ExecutedPush, "/sqpd/executed_pushes", 10)
        self.create_subscription(JointState, "/joint_states", self._on_joint_state, 10)
        self._gripper = ActionClient(self, MoveGripper, gripper)
        self._gripper_name = gripper
        self._servers = [
            ActionServer(self, ExecutePush, "/sqpd/execute_push", self._execute_push,
                         cancel_callback=lambda _: CancelResponse.ACCEPT),
            ActionServer(self, ExecuteGrasp, "/sqpd/execute_grasp", self._execute_grasp,
                         cancel_callback=lambda _: CancelResponse.ACCEPT)]
        self.create_timer(WATCH_PERIOD_S, self._watch)
        self.get_logger().info(f"push_executor up: {arm_id}, /sqpd/execute_push and "
                               f"/sqpd/execute_grasp, gripper on {gripper}")

    def destroy_node(self) -> None:
        """Stop a running motion (hold the measured position), then destroy the node."""
        if self._motion is not None and self._state is not None:
            self._send(self._planner.stop(self._state[0]))
        for server in self._servers:
            server.destroy()
        super().destroy_node()

    # ------------------------------------------------------------------------ joint states
    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_joint_state(self, msg: JointState) -> None:
        positions = dict(zip(msg.name, msg.position, strict=False))
        missing = [n for n in self._arm.joint_names if n not in positions]
        if missing or len(msg.position) != len(msg.name):
            self._refusals.log("joint_state", f"ignored /joint_states: {len(msg.name)} names, "
                               f"{len(msg.position)} positions, missing {missing}")
            return
        q = np.array([positions[n] for n in self._arm.joint_names], dtype=np.float64)
        if not np.all(np.isfinite(q)):
            self._refusals.log("joint_state", f"ignored /joint_states: non-finite {q.tolist()}")
            return
        fingers = [positions.get(n) for n in self._fingers]
        width = None if None in fingers else float(sum(fingers))  # type: ignore[arg-type]
        self._state = (q, width, self._now())
        self._watch()

    def _fresh_joints(self) -> np.ndarray:
        """(7,) arm joints of the newest joint state; _GoalError when none is fresh."""
        if self._state is None:
            raise _GoalError("joint_state_age", "no /joint_states received yet")
        q, _, received = self._state
        age = (self._now() - received) * 1e-9
        if age > self._max_age:
            raise _GoalError("joint_state_age", f"the newest /joint_states is {age:.3f} s old, "
                           f"more than max_joint_state_age = {self._max_age} s")
        return q.copy()

    # ------------------------------------------------------------------------ trajectories
    def _send(self, trajectory: ArmTrajectory) -> None:
        msg = JointTrajectory(joint_names=list(trajectory.joint_names))  # stamp 0: start now
        for t, q, v in zip(trajectory.times, trajectory.positions, trajectory.velocities,
                           strict=True):
            nanoseconds = round(float(t) * 1e9)
            msg.points.append(JointTrajectoryPoint(
                positions=q.tolist(), velocities=v.tolist(),
                time_from_start=Duration(sec=nanoseconds // 10**9,
                                         nanosec=nanoseconds % 10**9)))
        self._publisher.publish(msg)

    async def _follow(self, trajectory: ArmTrajectory, handle: ServerGoalHandle | None,
                      feedback: Callable[[float, str], None] | None) -> tuple[str, str]:
        """Send ``trajectory`` and wait for its outcome ``(state, message)``; a cancel of
        ``handle`` stops the arm (and waits for it to rest) before ``canceled`` comes back."""
        now = self._now()
        motion = _Motion(trajectory, now,
                         now + round((trajectory.duration + self._margin) * 1e9), Future(),
                         feedback, handle)
        self._send(trajectory)
        self._motion = motion
        state, message = await motion.done
        self._motion = None
        if state == "stale":  # judged blind: hold where the plan has the arm now
            elapsed = (self._now() - motion.sent) * 1e-9
            self._send(self._planner.stop(_planned_position(trajectory, elapsed)))
            return "aborted", message
        if state == "canceled" and self._state is not None:
            stop = self._planner.stop(self._state[0])
            verdict = self._envelope.check(stop)
            if verdict is not None:
                self.get_logger().error(f"stop trajectory sent although the envelope says: "
                                        f"{verdict}")
            await self._follow(stop, None, None)
        return state, message

    def _watch(self) -> None:
        """Judge the running motion: canceled, reached, timed out; else send feedback."""
        motion = self._motion
        if motion is None or motion.done.done():
            return
        now = self._now()
        if motion.handle is not None and motion.handle.is_cancel_requested:
            motion.done.set_result(("canceled", "canceled"))
            return
        trajectory = motion.trajectory
        silent = (now - self._state[2]) * 1e-9 if self._state is not None else math.inf
        if silent > self._max_age:
            motion.done.set_result(("stale", f"stale /joint_states: none for {silent:.3f} s "
                                    f"(max_joint_state_age {self._max_age} s) during the motion; "
                                    "the arm was stopped where the trajectory had it"))
            return
        q = None if self._state is None else self._state[0]
        error = math.inf if q is None else float(np.max(np.abs(q - trajectory.positions[-1])))
        if now - motion.sent >= trajectory.duration * 1e9 and error <= self._tolerance:
            motion.done.set_result(("succeeded", ""))
        elif now > motion.deadline:
            motion.done.set_result(("aborted", f"timeout: the arm is {error:.4f} rad from the "
                                    f"final point {self._margin} s after the trajectory's "
                                    f"{trajectory.duration:.2f} s"))
        elif (q is not None and motion.feedback is not None
              and now - motion.last_feedback >= self._feedback_period * 1e9):
            motion.segment, t = trajectory.locate(q, motion.segment)
            motion.last_feedback = now
            motion.feedback(t / trajectory.duration, trajectory.phases[motion.segment])

    # ------------------------------------------------------------------------ gripper
    async def _move_gripper(self, width: float, force: float, tolerance: float
                            ) -> tuple[bool, str, float]:
        """One MoveGripper goal: (success, message, measured width [m])."""
        if not self._gripper.server_is_ready():
            raise _GoalError("gripper", f"gripper action {self._gripper_name} is not available")
        sent = await self._gripper.send_goal_async(MoveGripper.Goal(
            width=width, speed=self._gripper_speed, force=force, tolerance=tolerance))
        if not sent.accepted:
            return False, f"the gripper rejected width {width:.4f} m", math.nan
        result = (await sent.get_result_async()).result
        return bool(result.success), str(result.message), float(result.width)

    # ------------------------------------------------------------------------ goals
    def _refuse(self, handle: ServerGoalHandle, refusal: _GoalError, result: _Result) -> _Result:
        """Abort ``handle`` with the refusal as ``result.message`` (logged, rate-limited)."""
        action = type(result).__name__[:-len("_Result")]
        self._refusals.log(f"{action}_{refusal.kind}", f"refused {action}: {refusal}")
        handle.abort()
        result.success, result.message = False, str(refusal)
        return result

    def _claim(self) -> None:
        if self._busy:
            raise _GoalError("busy", "busy: another push or grasp is running")
        self._busy = True

    def _checked(self, plan: ArmTrajectory | PlanFailure) -> ArmTrajectory:
        """The plan if it exists and passes the envelope; else _GoalError with the reason."""
        if isinstance(plan, PlanFailure):
            raise _GoalError("plan", f"no plan ({plan.reason}): {plan.message}")
        verdict = self._envelope.check(plan)
        if verdict is not None:
            raise _GoalError("envelope", f"safety envelope: {verdict}")
        return plan

    async def _execute_push(self, handle: ServerGoalHandle) -> ExecutePush.Result:
        push = handle.request.push
        start = np.array([push.start.x, push.start.y, push.start.z], dtype=np.float64)
        result = ExecutePush.Result()
        claimed = False
        try:
            error = self._envelope.push_goal_error(start, push.yaw, push.distance)
            if error:
                raise _GoalError("goal", f"invalid goal: {error}")
            self._claim()
            claimed = True
            plan = self._checked(self._planner.push(
                start, push.yaw, push.distance, self._fresh_joints(),
                self._home if self._return_home else None))
            width = None if self._state is None else self._state[1]
            if width is None or width > 0.005:
                ok, message, _ = await self._move_gripper(0.0, 0.0, 0.0)
                if not ok:
                    raise _GoalError("gripper", f"the gripper did not close: {message}")
            started = self.get_clock().now().to_msg()
            state, message = await self._follow(plan, handle, partial(
                self._push_feedback, handle))
        except _GoalError as refusal:
            return self._refuse(handle, refusal, result)
        finally:
            if claimed:
                self._busy = False
        self._executed.publish(ExecutedPush(
            header=Header(stamp=self.get_clock().now().to_msg(), frame_id=self._arm.base_frame),
            start=started, push=push, push_speed=self._push_speed,
            success=state == "succeeded", message=message))
        return self._end(handle, state, message, result)

    def _push_feedback(self, handle: ServerGoalHandle, progress: float, phase: str) -> None:
        handle.publish_feedback(ExecutePush.Feedback(progress=progress, phase=phase))

    def _end(self, handle: ServerGoalHandle, state: str, message: str, result: _Result
             ) -> _Result:
        """Finish ``handle`` in ``state`` with ``message``."""
        {"succeeded": handle.succeed, "aborted": handle.abort,
         "canceled": handle.canceled}[state]()
        result.success, result.message = state == "succeeded", message
        if state != "succeeded":
            self.get_logger().info(f"{type(result).__name__[:-len('_Result')]} {state}: "
                                   f"{message}")
        return result

    def _grasp_goal(self, goal: ExecuteGrasp.Goal) -> tuple[np.ndarray, float, float]:
        """(hand pose (4, 4), approach distance [m], lift height [m]) of a valid grasp goal;
        _GoalError with the reason otherwise."""
        p, o = goal.hand.position, goal.hand.orientation
        position = np.array([p.x, p.y, p.z], dtype=np.float64)
        quaternion = np.array([o.x, o.y, o.z, o.w], dtype=np.float64)
        error = self._envelope.grasp_goal_error(position, quaternion, goal.width, goal.force,
                                                goal.approach_distance, goal.lift_height)
        if error:
            raise _GoalError("goal", f"invalid goal: {error}")
        hand = received_pose(position, quaternion)  # what the grasp check planned
        return (hand, goal.approach_distance or self._grasp_defaults[0],
                goal.lift_height or self._grasp_defaults[1])

    def _grasp_plan(self, hand: np.ndarray, approach: float, lift: float) -> GraspMotion:
        """The checked reach and lift of a grasp from the current joints."""
        motion = self._planner.grasp(hand, self._fresh_joints(), approach, lift)
        if isinstance(motion, PlanFailure):
            raise _GoalError("plan", f"no plan ({motion.reason}): {motion.message}")
        return GraspMotion(self._checked(motion.reach), self._checked(motion.lift))

    async def _execute_grasp(self, handle: ServerGoalHandle) -> ExecuteGrasp.Result:
        goal = handle.request
        result = ExecuteGrasp.Result()
        claimed = False
        feedback = partial(self._grasp_feedback, handle)
        try:
            hand, approach, lift = self._grasp_goal(goal)
            self._claim()
            claimed = True
            motion = self._grasp_plan(hand, approach, lift)
            feedback(0.0, "open")
            ok, message, _ = await self._move_gripper(goal.width, 0.0, 0.0)
            if not ok:
                raise _GoalError("gripper", f"the gripper did not open to {goal.width} m: "
                                 f"{message}")
            state, message = await self._follow(motion.reach, handle, feedback)
            if state == "succeeded":
                state, message = await self._close_and_lift(goal, motion.lift, handle, result)
        except _GoalError as refusal:
            return self._refuse(handle, refusal, result)
        finally:
            if claimed:
                self._busy = False
        return self._end(handle, state, message, result)

    async def _close_and_lift(self, goal: ExecuteGrasp.Goal, lift: ArmTrajectory,
                              handle: ServerGoalHandle, result: ExecuteGrasp.Result
                              ) -> tuple[str, str]:
        """Grasp (succeeds when the fingers stop in [min_hold_width, width]), lift, and fill
        ``result.width`` / ``holding`` from the fingers after the lift; the lift's outcome,
        ``aborted`` when nothing is held."""
        feedback = partial(self._grasp_feedback, handle)
        feedback(0.0, "close")
        held, grip_message, width = await self._move_gripper(
            (goal.width + self._min_hold) / 2, goal.force, (goal.width - self._min_hold) / 2)
        state, message = await self._follow(lift, handle, feedback)
        measured = None if self._state is None else self._state[1]
        result.width = width if measured is None else measured
        result.holding = held and result.width >= self._min_hold
        if state == "succeeded" and not result.holding:
            reason = grip_message or "the fingers closed"
            return "aborted", f"nothing grasped: {reason} (width {result.width:.4f} m)"
        return state, message

    def _grasp_feedback(self, handle: ServerGoalHandle, progress: float, phase: str) -> None:
        handle.publish_feedback(ExecuteGrasp.Feedback(progress=progress, phase=phase))


def _home_joints(node: Node, home: list[float]) -> np.ndarray:
    """The home_joints parameter as (7,) joints [rad]; ParameterError unless within limits."""
    q = np.asarray(home, dtype=np.float64)
    arm = arm_model(str(node.get_parameter("arm_id").value))
    if q.shape != (7,) or not np.all(np.isfinite(q)) or not arm.within_limits(q):
        raise ParameterError(node, "home_joints", list(home), f"7 finite joint angles within "
                             f"the {arm.arm_id} limits [rad]")
    return q


def main(args: list[str] | None = None) -> None:
    run_node(PushExecutor, args)


if __name__ == "__main__":
    main()
