"""mpc_planner: runs one manipulation task closed-loop, action server ``/sqpd/run_task``.

Thin adapter around sqpd_core.planning (sampling MPC of appendix D.3 / E.4). A RunTask goal is
checked (:func:`sqpd_ros.task_goal.parse_goal`); a malformed one is accepted and aborted at once
with reason ``invalid_goal`` and the why in ``message`` (a ROS 2 goal rejection carries no
reason). Then, up to ``max_steps`` pushes:

1. wait for a fresh ``/sqpd/objects``: stamped after the goal started, or ``observation_delay``
   after the last push ended (node clock: sim time under ``use_sim_time``); none within
   ``perception_timeout`` -> ``perception_timeout``. Objects are put in tracked order
   (:mod:`sqpd_ros.task_goal`); an observation with another object count than the last used
   one is skipped, more than ``perception_retries`` in a row -> ``object_count_changed``,
   except in the tasks that need no identities (singulation, moving without target_ids), which
   plan on it as it is (objects pushed together and seen as one may come apart again) but never
   count it as done, and in those that need the target's only (grasping, interactive moving),
   which plan on it where :func:`~sqpd_ros.task_goal.find_target` finds the target in it; an
   object centre outside the workspace -> ``object_left_workspace``; a goal that names its
   target by ``target_positions`` where the first observation has no object there ->
   ``target_not_found``;
2. ``task_done`` on the observed state -> ``done`` (grasping: then the grasp of
   :class:`~sqpd_core.planning.grasp.GraspPlanner` is executed on ``/sqpd/execute_grasp``;
   where the executor refused it before anything moved (no IK along the descent, the safety
   envelope: it sent no feedback, which it does from its first motion on), the next valid
   grasp (another position, or the hand turned by pi) is tried, up to ``grasp_attempts`` in
   all; a grasp that ran and failed -> ``grasp_failed``); after ``max_steps`` pushes ->
   ``max_steps`` (a failure);
3. one MPC step, :func:`sqpd_core.planning.mpc.plan_push`. ``planner: model`` predicts with the
   dynamics service through :class:`~sqpd_ros.service_dynamics.ServiceDynamics` (all K
   candidates of a horizon-1 step in one PredictPush request; ``dynamics_unavailable`` when it
   does not answer after its retries), on the D.1 push grid cut to the ``push_heights`` lowest
   heights (default 2: 0 and 4.8 cm above the table; higher pushes tip tall objects, which no
   planar model predicts), and a height only where it is at most ``MPC_TIP_RATIO`` times the
   pushed object's footprint extent ahead of its centre (a 4.8 cm push tips a slender
   standing object over, :mod:`~sqpd_core.planning.push_sampler`); ``planner: random`` takes
   one uniformly drawn
   collision-free candidate (the D.1 draw of plan_push with one sequence and the no-motion
   model, no dynamics). No collision-free push, or every sampled sequence predicted to leave
   the workspace -> ``no_valid_push``;
4. the chosen push on ``/sqpd/execute_push``. After a failed push the loop goes on from a
   fresh observation: where no object moved (more than ``UNCHANGED_TOLERANCE``) the push was
   refused (e.g. no IK): it is not counted as a step and the next best push of the same MPC
   step is tried (the authors' rule; a new MPC step, i.e. a new draw, once the step has no
   feasible candidate left), ``max_push_refusals`` in a row -> ``execution_failed``;
   a failed push that moved the scene counts as a step, then a new MPC step,
   ``max_execution_failures`` of them in a row -> ``execution_failed``;
5. feedback: the step, the chosen push and its cost, the observed objects and the predicted ones
   after the push (Superquadric.id = tracked index), the wall times of the step's parts.

An unexpected exception of the loop (a defect) ends the run with ``internal_error``, the
exception in ``message`` and its traceback in the log.

A cancel is honoured between steps and while waiting (for an observation, a push: the push goal
is canceled too) -> ``canceled``. One goal at a time: a goal while another runs -> ``busy``.
Timeouts bound compute and transport, so they are steady-clock (wall) seconds; "fresh" is
judged on stamps, in the node clock's time.
"""

from __future__ import annotations

import time
import traceback
from collections import deque
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
import rclpy
from geometry_msgs.msg import Point
from rclpy.action import ActionClient, ActionServer, CancelResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from sqpd_core.cell import CellGeometry
from sqpd_core.dynamics.features import shape_class_from_exponents
from sqpd_core.dynamics.interface import ObjectSet
from sqpd_core.dynamics.registry import create_backend
from sqpd_core.dynamics.rollout import ActionFrame, resolve_pushes
from sqpd_core.geometry import pose_from_pos_quat, pose_to_pos_quat
from sqpd_core.kinematics import ARM_IDS, arm_model
from sqpd_core.planning.costs import GRASP_TASKS, Task, TaskKind, objects_on_table, task_done
from sqpd_core.planning.grasp import GraspChoice, GraspConfig, GraspPlanner
from sqpd_core.planning.gripper import Scene
from sqpd_core.planning.mpc import MPCConfig, MPCResult, plan_push
from sqpd_core.planning.push_sampler import MPC_TIP_RATIO, PushSamplerConfig
from sqpd_interfaces.action import ExecuteGrasp, ExecutePush, RunTask
from sqpd_interfaces.msg import Push, Superquadric, SuperquadricArray
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.client import call_service
from sqpd_ros.conversions import pose_msg, superquadric_arrays
from sqpd_ros.refusal_log import RefusalLog
from sqpd_ros.runner import ParameterError, declare, run_node
from sqpd_ros.service_dynamics import DynamicsUnavailableError, ServiceDynamics, scene_messages
from sqpd_ros.task_goal import (
    GoalError,
    GoalLimits,
    GoalSpec,
    TargetNotFoundError,
    associate,
    build_task,
    find_target,
    parse_goal,
)

PLANNERS = ("model", "random")
#: /sqpd/objects: reliable, as recognition publishes; a few kept, the planner picks by stamp.
OBJECTS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: Range of the table_z parameter [m] (as the other nodes').
TABLE_Z_BOUNDS = (-1.0, 1.5)
#: A failed push that moved no object more than this [m] (recognition noise is a few mm) left
#: the scene as planned on: the next best push of the same MPC step is tried.
UNCHANGED_TOLERANCE = 0.02
#: Opening added to the grasped extent before closing, capped at the hand's opening [m].
GRASP_CLEARANCE = 0.02


#: A node-clock step back larger than this ends a run: its clock source restarted [s].
CLOCK_JUMP_BACK_S = 1.0


class _Yield:
    """Awaiting it hands control back to the executor once (one spin of the node)."""

    def __await__(self):
        yield


class _RunEnded(Exception):  # noqa: N818 (control flow, not an error)
    """Ends a run: ``reason`` (RunTask.Result.reason) and ``message``."""

    def __init__(self, reason: str, message: str = "") -> None:
        super().__init__(message)
        self.reason = reason
        self.message = message


@dataclass
class _Tracked:
    """The run's state between steps: the task, the first observation's object count, where
    the objects of the last used observation are expected and which of them is the target."""

    task: Task  # its target indexes the first observation's tracked order
    count: int  # objects in the first observation
    reference_xy: np.ndarray  # (M, 2) float64 where the last used observation's objects are
    #                           expected [m], base frame, in its tracked order
    target_size: np.ndarray  # (3,) float64 the target's half-extents, first observation [m]
    target: int  # the target's index in reference_xy

    @property
    def identity_free(self) -> bool:
        """Whether the task needs no object identities: singulation, moving without targets
        (each object to its nearest goal). Such a run plans on an observation with another
        object count too (two objects pushed together that segmentation sees as one)."""
        return (self.task.kind is TaskKind.SINGULATION
                or (self.task.kind is TaskKind.MOVING and not self.task.labelled))

    @property
    def target_only(self) -> bool:
        """Whether the task needs the target's identity only (grasping, interactive moving):
        such a run plans on an observation with another object count where the target is found
        in it (:func:`~sqpd_ros.task_goal.find_target`)."""
        return self.task.kind in GRASP_TASKS or self.task.kind is TaskKind.INTERACTIVE_MOVING

    @property
    def step_task(self) -> Task:
        """The task on the last used observation (its target index in that order)."""
        return replace(self.task, target=self.target) if self.target_only else self.task

    def match(self, xy: np.ndarray, sizes: np.ndarray) -> tuple[np.ndarray, int] | None:
        """``(order, target)`` of an observation with centres ``xy`` (M, 2) [m] and
        half-extents ``sizes`` (M, 3) [m]: the observed objects in tracked order and the target's
        index in it; None where the observation cannot be used (see the module docstring)."""
        if len(xy) == len(self.reference_xy):
            return associate(xy, self.reference_xy), self.target
        if self.identity_free:
            return np.arange(len(xy)), self.target
        if self.target_only:
            found = find_target(xy, sizes, self.reference_xy[self.target], self.target_size)
            return None if found is None else (np.arange(len(xy)), found)
        return None


class MPCPlanner(Node):
    """Serves /sqpd/run_task (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__("mpc_planner")
        param = partial(declare, self)
        arm_id = param("arm_id", "panda", "Franka arm: objects in <arm_id>_link0, grasp IK",
                       choices=ARM_IDS)
        self._planner = param("planner", "model", "model: MPC over /sqpd/predict_push; random: "
                              "one uniformly drawn collision-free push, no dynamics",
                              choices=PLANNERS)
        max_samples = param("max_samples", 2000, "largest num_samples a goal may ask for",
                            bounds=(1, 100000))
        samples = param("num_samples", 100, "action sequences per MPC step of a goal that "
                        "says 0 (appendix D.3: 100)", bounds=(1, 100000),
                        constraints="at most max_samples")
        max_steps = param("max_steps_limit", 100, "largest max_steps a goal may ask for",
                          bounds=(1, 10000))
        steps = param("max_steps", 10, "pushes of a goal that says 0 (appendix D.3: 10)",
                      bounds=(1, 10000), constraints="at most max_steps_limit")
        horizon = param("max_horizon", 5, "largest horizon a goal may ask for", bounds=(1, 20))
        self._limits = _limits(self, steps, max_steps, samples, max_samples, horizon)
        self._seed = param("seed", 0, "seed of the MPC draws; goal i of the node's life draws "
                           "from default_rng([seed, i])", bounds=(0, 2**31 - 1))
        self._cell = CellGeometry(table_z=param(
            "table_z", CellGeometry.table_z, "table top height in the base frame [m]; measure "
            "it on the real cell", bounds=TABLE_Z_BOUNDS))
        self._timeouts = {name: param(name, default, text, bounds=bounds) for name, default,
                          text, bounds in _TIMEOUTS}
        heights = param("push_heights", 2, "push heights the MPC samples, the lowest first, "
                        "0.048 m apart from the table top (appendix D.1 has 5; the planar models "
                        "cannot predict a tipped object, and a tipped cylinder rolls off the "
                        "table: 2 = 0 and 4.8 cm, as the authors' controller clamps them)",
                        bounds=(1, PushSamplerConfig.num_heights))
        self._sampler = PushSamplerConfig(num_heights=heights, tip_ratio=MPC_TIP_RATIO)
        self._stuck_horizon = param("stuck_horizon", MPCConfig.stuck_horizon, "interactive moving: "
                                    "a step where no sequence is predicted to lower the cost is "
                                    "planned again with one push more per sequence, up to this "
                                    "many (sqpd_core.planning.mpc step 6); at most the goal's "
                                    "horizon = off", bounds=(0, 20))
        attempts = param("prediction_attempts", 3, "PredictPush requests sent before a run "
                         "fails with dynamics_unavailable", bounds=(1, 100))
        self._retries = param("perception_retries", 3, "observations in a row with another "
                              "object count than the first before a run fails", bounds=(0, 100))
        self._max_failures = param("max_execution_failures", 3, "failed pushes in a row (that "
                                   "moved the scene) before a run fails", bounds=(1, 100))
        self._max_refusals = param("max_push_refusals", 20, "refused pushes in a row (failed, "
                                   "nothing moved: e.g. no IK) the next best candidates replace "
                                   "before a run fails", bounds=(0, 1000))
        self._execute_grasp = param("execute_grasp", True, "grasping tasks: execute the found "
                                    "grasp on /sqpd/execute_grasp (false: a valid grasp ends "
                                    "the run, the paper's criterion)")
        self._grasp_force = param("grasp_force", 20.0, "grasp force of /sqpd/execute_grasp [N]",
                                  bounds=(0.1, 140.0))
        self._grasp_attempts = param("grasp_attempts", 4, "valid grasps tried in turn while "
                                     "the executor refuses them before any motion",
                                     bounds=(1, 20))
        neighbour_margin = param("grasp_neighbour_margin", 0.01, "grasping: the grasp check "
                                 "keeps this much more room [m] to the target's recognised "
                                 "neighbours than to the target, so that a grasp found on "
                                 "recognised shapes still has room among the true ones "
                                 "(GraspConfig.neighbour_margin)", bounds=(0.0, 0.05))
        self._frame = arm_model(arm_id).base_frame
        self._grasp_config = GraspConfig(arm_id=arm_id, cell=self._cell,
                                         neighbour_margin=neighbour_margin)
        self._grasp_planner: GraspPlanner | None = None
        self._objects: deque[SuperquadricArray] = deque(maxlen=OBJECTS_QOS.depth)
        self._refusals = RefusalLog(self.get_logger(), 5.0)
        self._goals = 0
        self._active = False
        self._clock_high = self._now_ns()  # latest node-clock time seen [ns]
        self.create_subscription(SuperquadricArray, "/sqpd/objects", self._on_objects,
                                 OBJECTS_QOS)
        self._push = ActionClient(self, ExecutePush, "/sqpd/execute_push")
        self._grasp = ActionClient(self, ExecuteGrasp, "/sqpd/execute_grasp")
        self._dynamics = (_DynamicsClient(self, self._timeouts["prediction_timeout"], attempts,
                                          self._timeouts["server_timeout"])
                          if self._planner == "model" else None)
        self._static = create_backend("static")
        self._server = ActionServer(self, RunTask, "/sqpd/run_task", self._on_execute,
                                    cancel_callback=lambda _: CancelResponse.ACCEPT)
        self.get_logger().info(f"serving /sqpd/run_task, planner '{self._planner}', objects in "
                               f"{self._frame}")

    def destroy_node(self) -> None:
        self._server.destroy()
        if self._dynamics is not None:
            self._dynamics.destroy()
        super().destroy_node()

    # ---------------------------------------------------------------- inputs
    def _on_objects(self, msg: SuperquadricArray) -> None:
        if msg.header.frame_id != self._frame:
            self._refusals.log("frame", f"ignored /sqpd/objects in frame "
                               f"{msg.header.frame_id!r}, expected {self._frame!r}")
            return
        self._objects.append(msg)

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _check_clock(self) -> None:
        """End the run when the node clock went back by more than CLOCK_JUMP_BACK_S: the
        /clock source (sim_bridge) restarted, so the scene is not the one planned on."""
        now = self._now_ns()
        if now < self._clock_high - round(CLOCK_JUMP_BACK_S * 1e9):
            high, self._clock_high = self._clock_high, now
            raise _RunEnded("clock_jumped", f"the node clock went back from {high / 1e9:.3f} s "
                            f"to {now / 1e9:.3f} s: the simulation (the /clock source) "
                            "restarted; the scene is not the one planned on")
        self._clock_high = max(self._clock_high, now)

    async def _until(self, handle: ServerGoalHandle, ready, timeout: float) -> bool:
        """Spin until ``ready()`` (True) or ``timeout`` wall seconds (False); a cancel request
        of the run ends it (:class:`_RunEnded` ``canceled``), and so does a clock that went
        back (``clock_jumped``, see :meth:`_check_clock`)."""
        deadline = time.monotonic() + timeout
        while not ready():
            if handle.is_cancel_requested:
                raise _RunEnded("canceled", "canceled by the client")
            self._check_clock()
            if time.monotonic() > deadline:
                return False
            await _Yield()
        return True

    # ---------------------------------------------------------------- the run
    async def _on_execute(self, handle: ServerGoalHandle) -> RunTask.Result:
        if self._active:
            return self._finish(handle, _RunEnded("busy", "another goal is running"), 0, [])
        self._active = True
        self._goals += 1
        try:
            return await self._run(handle, np.random.default_rng([self._seed, self._goals - 1]))
        finally:
            self._active = False

    async def _run(self, handle: ServerGoalHandle, rng: np.random.Generator) -> RunTask.Result:
        steps, observed = 0, []
        try:
            spec = parse_goal(handle.request, self._limits, self._cell)
        except GoalError as err:
            return self._finish(handle, _RunEnded("invalid_goal", str(err)), 0, [])
        if spec.kind in GRASP_TASKS and self._grasp_planner is None:
            self._grasp_planner = GraspPlanner(self._grasp_config)
        after = self._clock_high = self._now_ns()  # a clock restart before the run is fine
        tracked: _Tracked | None = None
        failed: _Candidate | None = None
        failures = refusals = 0
        message = ""
        try:
            while True:
                t0 = time.perf_counter()
                msg = await self._observe(handle, after, tracked)
                objects, tracked, observed = self._tracked_scene(spec, msg, tracked)
                times = {"perception_ms": 1e3 * (time.perf_counter() - t0)}
                refused = failed is not None and _unchanged(failed.objects, objects)
                if refused:  # the failed push moved nothing: refused, not a push
                    steps, failures, refusals = steps - 1, failures - 1, refusals + 1
                    if refusals > self._max_refusals:
                        raise _RunEnded("execution_failed", f"{refusals} pushes in a row "
                                        f"refused, the last: {message}")
                else:
                    refusals = 0
                if failures >= self._max_failures:
                    raise _RunEnded("execution_failed", f"{failures} failed pushes in a row, "
                                    f"the last: {message}")
                if ((objects.num_objects == tracked.count or tracked.target_only)
                        and await self._done(handle, tracked.step_task, objects)):
                    return self._finish(handle, None, steps, observed)
                if steps >= spec.max_steps:
                    raise _RunEnded("max_steps", f"not done after {steps} pushes")
                push = failed.next() if refused else None
                if push is None:  # a new MPC step (also when a step's candidates ran out)
                    plan = self._plan(spec, tracked.step_task, objects, rng, times)
                    push = _Candidate(plan, 0, objects, self._cell.table_z)
                if push.predicted is not None:
                    tracked.reference_xy = push.predicted[:, :2, 3].copy()
                ok, message = await self._execute_push(handle, push, times)
                if not ok:  # the scene may not have moved as predicted
                    tracked.reference_xy = objects.poses[:, :2, 3].copy()
                steps += 1
                self._feedback(handle, steps - 1, push, objects, observed, times)
                failed = None if ok else push
                failures = 0 if ok else failures + 1
                after = self._now_ns() + round(1e9 * self._timeouts["observation_delay"])
        except _RunEnded as stop:
            return self._finish(handle, stop, steps, observed)
        except Exception as err:  # a defect: the goal still ends with a reason, never silently
            self.get_logger().error(f"run failed:\n{traceback.format_exc()}")
            return self._finish(handle, _RunEnded("internal_error", f"{type(err).__name__}: "
                                                  f"{err}"), steps, observed)

    async def _observe(self, handle: ServerGoalHandle, after: int,
                       tracked: _Tracked | None) -> SuperquadricArray:
        """The first /sqpd/objects stamped after ``after`` [ns] that can be put in tracked
        order (:meth:`_Tracked.match`)."""
        timeout = self._timeouts["perception_timeout"]
        for _ in range(self._retries + 1):
            if not await self._until(handle, partial(self._has_fresh, after), timeout):
                raise _RunEnded("perception_timeout", f"no /sqpd/objects stamped after "
                                f"{after / 1e9:.3f} s within {timeout} s")
            msg = self._fresh(after)
            if not msg.objects:
                raise _RunEnded("no_objects", "recognition sees no objects")
            if tracked is None:
                return msg
            a = superquadric_arrays(msg.objects)
            if tracked.match(a["positions"][:, :2], a["sizes"]) is not None:
                return msg
            count = len(tracked.reference_xy)
            after = _stamp_ns(msg)
        raise _RunEnded("object_count_changed", f"{len(msg.objects)} objects observed "
                        f"{self._retries + 1} times in a row, {count} in the last used "
                        "observation (an object fell off, or segmentation merged or split "
                        "objects; a task with a target: the target was not found either)")

    def _fresh(self, after: int) -> SuperquadricArray:
        """The first kept /sqpd/objects stamped after ``after`` [ns] (see :meth:`_has_fresh`)."""
        return next(m for m in self._objects if _stamp_ns(m) > after)

    def _has_fresh(self, after: int) -> bool:
        return any(_stamp_ns(m) > after for m in self._objects)

    def _tracked_scene(self, spec: GoalSpec, msg: SuperquadricArray, tracked: _Tracked | None
                       ) -> tuple[ObjectSet, _Tracked, list[Superquadric]]:
        """The observation in tracked order, the (new) tracking state and the objects as
        messages (id = tracked index)."""
        a = superquadric_arrays(msg.objects)
        if tracked is None:
            try:
                task, order = build_task(spec, a["ids"], a["positions"][:, :2], a["sizes"],
                                         a["e2"])
            except TargetNotFoundError as err:
                raise _RunEnded("target_not_found", str(err)) from None
            except GoalError as err:
                raise _RunEnded("invalid_goal", str(err)) from None
            tracked = _Tracked(task, len(order), a["positions"][order, :2],
                               a["sizes"][order][task.target], task.target)
        else:
            matched = tracked.match(a["positions"][:, :2], a["sizes"])
            if matched is None:  # _observe returns only observations that match
                raise ValueError("an observation that cannot be put in tracked order")
            order, tracked.target = matched
        poses = pose_from_pos_quat(a["positions"][order], a["quaternions"][order])
        objects = ObjectSet(poses, a["sizes"][order], a["e1"][order], a["e2"][order],
                            self._cell.table_z)
        if not objects_on_table(objects.poses, objects.table_z, self._cell):
            raise _RunEnded("object_left_workspace", "an observed object centre is outside "
                            "the workspace or below the table")
        tracked.reference_xy = objects.poses[:, :2, 3].copy()
        return objects, tracked, scene_messages(objects)

    def _plan(self, spec: GoalSpec, task: Task, objects: ObjectSet, rng: np.random.Generator,
              times: dict[str, float]) -> MPCResult:
        """One MPC step (see the module docstring); fills ``times``."""
        shape_class = shape_class_from_exponents(objects.e1, objects.e2)
        grasp = self._grasp_planner
        grasp_s = grasp.elapsed_s if grasp is not None else 0.0
        t0 = time.perf_counter()
        if self._dynamics is None:
            model, config = self._static, MPCConfig(num_sequences=1, horizon=1, stuck_horizon=0,
                                                    sampler=self._sampler, cell=self._cell)
        else:
            model = ServiceDynamics(self._dynamics.call, objects)
            config = MPCConfig(num_sequences=spec.num_samples, horizon=spec.horizon,
                               sampler=self._sampler, cell=self._cell,
                               stuck_horizon=self._stuck_horizon)
        try:
            plan = plan_push(model, objects, shape_class, task, config, rng,
                             grasp if task.kind in GRASP_TASKS else None)
        except DynamicsUnavailableError as err:
            raise _RunEnded("dynamics_unavailable", str(err)) from None
        plan_s = time.perf_counter() - t0
        prediction_s = model.elapsed_s if isinstance(model, ServiceDynamics) else 0.0
        grasp_s = (grasp.elapsed_s - grasp_s) if grasp is not None else 0.0
        # Without a plan every candidate was rejected: the step was its collision checks.
        collision_s = plan.collision_s if plan is not None else plan_s - prediction_s - grasp_s
        times.update(plan_ms=1e3 * plan_s, prediction_ms=1e3 * prediction_s,
                     grasp_ms=1e3 * grasp_s, collision_ms=1e3 * collision_s)
        if plan is None:
            raise _RunEnded("no_valid_push", "no push candidate is collision-free")
        if not np.isfinite(plan.cost):
            raise _RunEnded("no_valid_push", f"every one of the {len(plan.costs)} sampled "
                            "sequences is predicted to move an object out of the workspace")
        return plan

    async def _done(self, handle: ServerGoalHandle, task: Task, objects: ObjectSet) -> bool:
        """Whether the task is done on the observed state; grasping: then the grasp runs."""
        scene = Scene(objects.poses[None], objects.sizes, objects.e1, objects.e2,
                      objects.table_z)
        if not task_done(task, objects.poses, scene, self._cell, self._grasp_planner):
            return False
        if task.kind in GRASP_TASKS and self._execute_grasp:
            assert self._grasp_planner is not None  # task_done just used it
            choices = self._grasp_planner.valid_grasps(scene, task.target, executable=True,
                                                       limit=self._grasp_attempts)
            for attempt, choice in enumerate(choices, start=1):
                started: list[bool] = []  # feedback came: the executor began to move
                ok, message = await self._action(handle, self._grasp, self._grasp_goal(choice),
                                                 "/sqpd/execute_grasp", started)
                if ok:
                    return True
                if attempt == len(choices) or started:
                    raise _RunEnded("grasp_failed", f"grasp {attempt} of {len(choices)}: "
                                    f"{message}")
                self.get_logger().info(f"grasp {attempt} of {len(choices)} refused before any "
                                       f"motion ({message}): the next one")
        return True

    def _grasp_goal(self, choice: GraspChoice) -> ExecuteGrasp.Goal:
        """The ExecuteGrasp goal of a grasp: opened GRASP_CLEARANCE wider than the object."""
        width = min(choice.opening + GRASP_CLEARANCE,
                    self._grasp_config.collision.gripper.max_width)
        position, quaternion = pose_to_pos_quat(choice.hand)
        return ExecuteGrasp.Goal(hand=pose_msg(position, quaternion), width=width,
                                 force=self._grasp_force,
                                 approach_distance=self._grasp_config.approach_distance)

    async def _execute_push(self, handle: ServerGoalHandle, push: _Candidate,
                            times: dict[str, float]) -> tuple[bool, str]:
        """Run ``push`` on /sqpd/execute_push: (success, message); fills ``times``."""
        t0 = time.perf_counter()
        try:
            return await self._action(handle, self._push,
                                      ExecutePush.Goal(push=self._push_msg(push)),
                                      "/sqpd/execute_push")
        finally:
            times["execution_ms"] = 1e3 * (time.perf_counter() - t0)

    def _push_msg(self, push: _Candidate) -> Push:
        return Push(start=Point(x=float(push.start[0]), y=float(push.start[1]),
                                z=float(push.start[2])),
                    yaw=float(push.yaw), distance=self._cell.push_distance)

    async def _action(self, handle: ServerGoalHandle, client: ActionClient, goal,
                      name: str, started: list[bool] | None = None) -> tuple[bool, str]:
        """Send ``goal`` and wait for its result: (success, message); each feedback message
        appends True to ``started``. A cancel of the run cancels the goal first; an absent
        server, a server that leaves the graph while the goal runs, or no result in time ends
        the run."""
        t = self._timeouts
        if not await self._until(handle, client.server_is_ready, t["server_timeout"]):
            raise _RunEnded("execution_failed", f"{name} is not available after "
                            f"{t['server_timeout']} s")
        sent = client.send_goal_async(
            goal, None if started is None else (lambda _: started.append(True)))
        if not await self._until(handle, sent.done, t["server_timeout"]):
            raise _RunEnded("execution_failed", f"{name} did not answer the goal")
        child = sent.result()
        if not child.accepted:
            return False, f"{name} rejected the goal"
        result = child.get_result_async()
        try:  # a server that leaves the graph (a dead executor) will not answer: stop then
            finished = await self._until(
                handle, lambda: result.done() or not client.server_is_ready(),
                t["execution_timeout"])
        except _RunEnded:
            child.cancel_goal_async()
            await self._until(_NeverCanceled(), result.done, t["server_timeout"])
            raise
        if finished and not result.done():
            raise _RunEnded("execution_failed", f"{name} left the graph before its result "
                            "(its node died?)")
        if not finished:
            child.cancel_goal_async()
            raise _RunEnded("execution_failed", f"{name} gave no result within "
                            f"{t['execution_timeout']} s")
        answer = result.result().result
        return bool(answer.success), str(answer.message)

    def _feedback(self, handle: ServerGoalHandle, step: int, push: _Candidate,
                  objects: ObjectSet, observed: list[Superquadric],
                  times: dict[str, float]) -> None:
        predicted = ([] if push.predicted is None else scene_messages(ObjectSet(
            push.predicted, objects.sizes, objects.e1, objects.e2, objects.table_z)))
        handle.publish_feedback(RunTask.Feedback(
            step=step, best_cost=push.cost, chosen_push=self._push_msg(push),
            predicted_objects=predicted, observed_objects=observed, **times))

    def _finish(self, handle: ServerGoalHandle, stop: _RunEnded | None, steps: int,
                final: list[Superquadric]) -> RunTask.Result:
        """End the goal: succeeded (``stop`` None: done), canceled or aborted."""
        reason, message = ("done", "") if stop is None else (stop.reason, stop.message)
        if stop is None:
            handle.succeed()
        elif reason == "canceled":
            handle.canceled()
        else:
            handle.abort()
        self.get_logger().info(f"run ended after {steps} pushes: {reason}"
                               + (f" ({message})" if message else ""))
        return RunTask.Result(success=stop is None, steps=steps, reason=reason,
                              final_objects=final, message=message)


class _Candidate:
    """The push of rank ``rank`` (0 = the best) of an MPC step on ``objects``.

    Attributes:
        start: (3,) float64 push point [m], base frame. yaw: [rad]. cost: its sequence's cost.
        predicted: (N, 4, 4) float64 poses predicted after it (the best push only; None for
            the others, whose predictions the MPC result does not keep).
    """

    def __init__(self, plan: MPCResult, rank: int, objects: ObjectSet, table_z: float) -> None:
        index = int(np.argsort(plan.costs, kind="stable")[rank])
        self.plan, self.rank, self.objects = plan, rank, objects
        self.cost = float(plan.costs[index])
        if rank == 0:
            self.start, self.yaw, self.predicted = plan.start, plan.yaw, plan.predicted[0]
        else:
            push = resolve_pushes(plan.actions[index:index + 1, 0], ActionFrame.OBJECT_RELATIVE,
                                  objects.poses[None], table_z)
            self.start, self.yaw, self.predicted = push.start[0], float(push.yaw[0]), None
        self._table_z = table_z

    def next(self) -> _Candidate | None:
        """The next best push of the same MPC step; None when no feasible one is left."""
        rank = self.rank + 1
        if rank >= len(self.plan.costs) or not np.isfinite(
                np.sort(self.plan.costs, kind="stable")[rank]):
            return None
        return _Candidate(self.plan, rank, self.objects, self._table_z)


def _unchanged(before: ObjectSet, after: ObjectSet) -> bool:
    """Whether no tracked object moved more than UNCHANGED_TOLERANCE (xy) between the two."""
    if before.num_objects != after.num_objects:
        return False
    moved = np.linalg.norm(after.poses[:, :2, 3] - before.poses[:, :2, 3], axis=-1)
    return bool(moved.max() < UNCHANGED_TOLERANCE)


class _NeverCanceled:
    """A stand-in goal handle whose cancel is never requested (waiting out a child goal)."""

    is_cancel_requested = False


class _DynamicsClient:
    """The /sqpd/predict_push client on a private node and executor, so a call can block
    inside plan_push (the planner's own executor is busy running the goal)."""

    def __init__(self, owner: Node, timeout: float, attempts: int, wait: float) -> None:
        self._timeout = timeout  # per attempt [s, wall]
        self._attempts = attempts
        self._wait = wait  # for the service to appear [s, wall]
        self._node = rclpy.create_node(f"{owner.get_name()}_dynamics_client",
                                       context=owner.context, use_global_arguments=False)
        self._executor = SingleThreadedExecutor(context=owner.context)
        self._executor.add_node(self._node)
        self._client = self._node.create_client(PredictPush, "/sqpd/predict_push")

    def call(self, request: PredictPush.Request) -> PredictPush.Response:
        """One request; TimeoutError when the service is absent or never answers."""
        deadline = time.monotonic() + self._wait
        while not self._client.service_is_ready():
            if time.monotonic() > deadline:
                raise TimeoutError(f"/sqpd/predict_push is not available after {self._wait} s")
            self._executor.spin_once(timeout_sec=0.05)
        return call_service(self._client, request,
                            lambda t: self._executor.spin_once(timeout_sec=t),
                            timeout=self._timeout * self._attempts, resend_after=self._timeout)

    def destroy(self) -> None:
        self._executor.shutdown()
        self._node.destroy_node()


#: (name, default, description, bounds) of the planner's time parameters.
_TIMEOUTS = (
    ("perception_timeout", 30.0, "longest wait for a fresh /sqpd/objects [s, wall]",
     (0.1, 3600.0)),
    ("observation_delay", 0.2, "an observation counts when stamped this long after the push "
     "ended: the objects settle [s, node clock]", (0.0, 10.0)),
    ("prediction_timeout", 30.0, "a PredictPush request unanswered this long is sent again "
     "[s, wall]", (0.1, 3600.0)),
    ("server_timeout", 30.0, "longest wait for a service or action server to appear [s, wall]",
     (0.1, 3600.0)),
    ("execution_timeout", 300.0, "longest wait for a push or grasp result [s, wall]",
     (1.0, 36000.0)),
)


def _limits(node: Node, steps: int, max_steps: int, samples: int, max_samples: int,
            horizon: int) -> GoalLimits:
    """The goal limits; ParameterError where a default exceeds its limit."""
    if steps > max_steps:
        raise ParameterError(node, "max_steps", steps, f"at most max_steps_limit ({max_steps})")
    if samples > max_samples:
        raise ParameterError(node, "num_samples", samples, f"at most max_samples ({max_samples})")
    return GoalLimits(default_steps=steps, max_steps=max_steps, default_samples=samples,
                      max_samples=max_samples, max_horizon=horizon)


def _stamp_ns(msg: SuperquadricArray) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def main(args: list[str] | None = None) -> None:
    run_node(MPCPlanner, args)


if __name__ == "__main__":
    main()
