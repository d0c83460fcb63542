"""``sqpd task``: seeded closed-loop trials of a task through the whole node graph, judged on
the simulator's ground truth.

The graph runs as real processes (the installed executables), every node with
``use_sim_time: true`` on sim_bridge's ``/clock``: sim_bridge, cloud_preprocessor, segmentation,
recognition, dynamics_server (``backend`` = the planner; none for ``random``), push_executor and
mpc_planner (``planner: model``, or ``random``). Their logs go to files in the run directory;
the terminal shows a progress bar over the trials and the summary.

Each trial: ``/sim/reset_scene`` drops a seeded scene (trial i uses object set
``object_sets[i % len]``: the paper's two object sets per task are not given in numbers, so the
two libraries of appendix D.1 stand in; seed ``seed + i``, then ``+ 1000 k`` where the drop fails,
the task already holds in the dropped scene or, grasping, the target could not be grasped even
with its neighbours gone: :func:`_solvable`), then a RunTask goal runs closed-loop: grasping
and interactive moving name the target by where it lies (``target_positions``: the true centre
of the object the task's rule picks on the true shapes), so the planner works on the object
the scene rule checked (the rules tie on true shapes: every library cylinder has e2 = 1, and
the recognised shapes can make another object win them). The trial
is judged on ``/sim/object_poses`` after the run (never on the recognised state), with the
paper's criteria (:func:`sqpd_core.planning.costs.task_done` on the true shapes and poses):

- success = the planner stopped with ``done`` AND the task holds in the true state;
- grasping: the planner executes the grasp it found (mpc_planner's ``execute_grasp``), so the
  task is judged on the true state before the grasp, after the last push (the paper's
  criterion: the true target has a valid, executable grasp there), AND the executed grasp must
  have lifted the true target by at least :data:`MIN_LIFT` (else failure ``not_lifted``). The
  true target has a valid grasp there when the grasp checks find one on the true shapes, or
  when the executed grasp itself lifted it by MIN_LIFT and moved no other object more than
  :data:`GRASP_UNDISTURBED`: the checks try a discrete set of grasps on the true body axes,
  and a grasp planned on the recognised axes (a few degrees off) that the checks do not
  contain lifted a box among neighbours (grasping_large at 7f8ebaa: 4 of 20 trials, 3 of them
  moving no other object more than 1 cm).
  The state after the lift is no judge of graspability: a target held 10 cm up has no
  executable grasp where it hangs;
- an object outside the workspace or below the table top (fell off) = failure ``fell_off``;
- the step limit = failure ``max_steps``; ``done`` on the recognised but not the true state =
  failure ``done_on_perception_only``; any other stop = failure with the planner's reason.

Per step the feedback gives the wall times (perception, plan, prediction, collision, grasp,
execution); the client adds the perception error (observed vs true poses before the push) and
the prediction error (predicted vs true after it), xy centre distances matched by the Hungarian
method [cm], the true object centres after the push (x, y, z [m], base frame; where a fall-off
happened) and the observed object count, and the real-time factor (sim seconds on /clock per
wall second) of every trial.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import Point, PoseArray
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.task import Future
from scipy.optimize import linear_sum_assignment
from tqdm import tqdm

from sim_bridge.cell.domains import domain as cell_domain
from sqpd_core.cell import CellGeometry
from sqpd_core.data.objects import OBJECT_SETS
from sqpd_core.geometry import pose_from_pos_quat
from sqpd_core.planning.costs import GRASP_TASKS, Task, TaskKind, objects_on_table, task_done
from sqpd_core.planning.grasp import GraspConfig, GraspPlanner
from sqpd_core.planning.gripper import Scene
from sqpd_core.planning.trajectory import MotionConfig
from sqpd_core.provenance import run_record
from sqpd_interfaces.action import ExecutePush, RunTask
from sqpd_interfaces.srv import PredictPush, ResetScene
from sqpd_ros.client import call_service
from sqpd_ros.conversions import superquadric_arrays
from sqpd_ros.runner import driver_context, use_own_domain
from sqpd_ros.task_command import PLANNERS
from sqpd_ros.task_goal import TASK_KINDS, default_target

#: Moving: one xy goal per object [m], base frame (the authors' simulated goals; inside the
#: workspace, 10-14 cm from where the objects are dropped).
MOVING_GOALS = ((0.4, -0.1), (0.3, 0.1), (0.5, 0.1))
#: Interactive moving: the target's goal xy [m] (appendix E.4).
INTERACTIVE_GOAL = (0.3, 0.0)
#: Objects per scene by task (the paper's sets are not given in numbers).
DEFAULT_OBJECTS = {"moving": 3, "singulation": 3, "interactive_moving": 3,
                   "grasping_clutter": 4, "grasping_large": 3}
#: Scene draws per trial before it is given up (a grasping trial's target must be graspable
#: alone but not in the scene: grasping_large, seed 0, trial 5 took 327 draws of 3 objects,
#: 131 of them with the target graspable already, since top grasps of tall objects count).
MAX_DRAWS = 1000
#: Seed offset between the draws of one trial.
DRAW_SEED_STEP = 1000
#: Rise of the true target's centre a grasping success needs [m]: half the executed lift.
MIN_LIFT = 0.5 * MotionConfig().lift_height
#: An executed grasp that lifted the true target by MIN_LIFT and moved no other object more
#: than this (xy) [m] is itself a valid grasp of the true state (the module docstring).
GRASP_UNDISTURBED = 0.01
#: Wall-time metrics of the feedback [ms].
STEP_TIMES = ("perception_ms", "plan_ms", "prediction_ms", "collision_ms", "grasp_ms",
              "execution_ms")


@dataclass(frozen=True)
class TrialConfig:
    """What ``sqpd task`` runs."""

    task: str  # RunTask task name
    trials: int = 20
    seed: int = 0
    planner: str = "sqpdnet"  # PLANNERS
    num_objects: int = 0  # 0 = DEFAULT_OBJECTS[task]
    max_steps: int = 10  # pushes per trial (appendix D.3)
    num_samples: int = 100  # MPC sequences per step (appendix D.3)
    horizon: int = 0  # pushes per MPC sequence; 0 = the task's (appendix D.3: 1, grasping 3)
    object_sets: tuple[str, ...] = OBJECT_SETS
    real_time_factor: float = 0.0  # sim_bridge's target; 0 = as fast as the CPU allows
    camera_rate: float = 2.0  # sim_bridge's /points2 rate [Hz, sim time] (its default: 5)
    dynamics_threads: int = 1  # torch threads of dynamics_server
    run_dir: Path = Path("logs/task")
    domain: str = "train"  # the simulated cell's profile (sim_bridge.cell.domains)
    graph_timeout: float = 120.0  # [s, wall] for the graph to come up
    trial_timeout: float = 3600.0  # [s, wall] for one RunTask result

    def __post_init__(self) -> None:
        if self.task not in TASK_KINDS:
            raise ValueError(f"task {self.task!r} unknown; one of {', '.join(TASK_KINDS)}")
        if self.planner not in PLANNERS:
            raise ValueError(f"planner {self.planner!r} unknown; one of {', '.join(PLANNERS)}")
        if self.trials < 1 or self.max_steps < 1 or self.num_samples < 1:
            raise ValueError("trials, max_steps and num_samples must be >= 1")
        if self.horizon < 0:
            raise ValueError(f"horizon must be >= 0 (0 = the task's), got {self.horizon}")
        if not 0 <= self.num_objects <= 4:
            raise ValueError(f"num_objects must be in 1..4 (0 = the task's), got "
                             f"{self.num_objects}")
        if not self.object_sets or not set(self.object_sets) <= set(OBJECT_SETS):
            raise ValueError(f"object_sets must be some of {OBJECT_SETS}, got {self.object_sets}")
        cell_domain(self.domain)  # ValueError naming the known ones

    @property
    def objects(self) -> int:
        return self.num_objects or DEFAULT_OBJECTS[self.task]


@dataclass
class _Graph:
    """The node processes of a run, each logging to ``<run_dir>/<name>.log`` (a restarted node
    appends: the log of the process it replaces is kept)."""

    processes: dict[str, subprocess.Popen] = field(default_factory=dict)

    def start(self, name: str, params: dict[str, object], log_dir: Path) -> None:
        executable = shutil.which(name)
        if executable is None:
            raise RuntimeError(f"{name} is not on PATH: build ros2_ws and `source env.sh`")
        argv = [executable, "--ros-args", "-p", "use_sim_time:=true"]
        argv += [a for k, v in params.items() for a in ("-p", f"{k}:={_param_text(v)}")]
        log = (log_dir / f"{name}.log").open("a")
        self.processes[name] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                                start_new_session=True)

    def dead(self) -> list[str]:
        return [name for name, p in self.processes.items() if p.poll() is not None]

    def stop(self) -> None:
        for proc in self.processes.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for proc in self.processes.values():
            try:
                proc.wait(15.0)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(15.0)


def _param_text(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _start_graph(config: TrialConfig, graph: _Graph) -> None:
    """Every node of the run (see the module docstring)."""
    logs = config.run_dir
    graph.start("sim_bridge", {"real_time_factor": config.real_time_factor,
                               "camera_rate": config.camera_rate,
                               "num_objects": config.objects, "domain": config.domain}, logs)
    for name in ("cloud_preprocessor", "segmentation", "recognition"):
        graph.start(name, {}, logs)
    graph.start("push_executor", {"push_speed": cell_domain(config.domain).push_speed}, logs)
    if config.planner != "random":
        graph.start("dynamics_server", {"backend": config.planner,
                                        "num_threads": config.dynamics_threads}, logs)
    graph.start("mpc_planner", {"planner": "random" if config.planner == "random" else "model",
                                "num_samples": config.num_samples, "seed": config.seed,
                                "max_steps": config.max_steps}, logs)


class _Client:
    """The trial driver's node: reset, RunTask, ground truth; on sim time (``/clock``)."""

    def __init__(self, context: rclpy.Context) -> None:
        self.node = rclpy.create_node(f"sqpd_task_{os.getpid()}", context=context,
                                      parameter_overrides=[Parameter("use_sim_time",
                                                                     value=True)])
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.reset = self.node.create_client(ResetScene, "/sim/reset_scene")
        self.run = ActionClient(self.node, RunTask, "/sqpd/run_task")
        self.push = ActionClient(self.node, ExecutePush, "/sqpd/execute_push")
        self.predict = self.node.create_client(PredictPush, "/sqpd/predict_push")
        self.truth: list[PoseArray] = []
        self.node.create_subscription(PoseArray, "/sim/object_poses", self._on_truth, 10)

    def _on_truth(self, msg: PoseArray) -> None:
        self.truth = [*self.truth[-4:], msg]

    def spin_until(self, ready, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not ready():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def now_s(self) -> float:
        return self.node.get_clock().now().nanoseconds / 1e9

    def truth_after(self, t: float, timeout: float) -> np.ndarray:
        """(N, 4, 4) true poses [m] of the first /sim/object_poses stamped after ``t`` [s]."""
        def fresh() -> PoseArray | None:
            return next((m for m in self.truth if _stamp_s(m) > t), None)

        if not self.spin_until(lambda: fresh() is not None, timeout):
            raise RuntimeError(f"no /sim/object_poses after {t:.2f} s sim time")
        return _pose_array(fresh())

    def destroy(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def _stamp_s(msg: PoseArray) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _pose_array(msg: PoseArray) -> np.ndarray:
    p = np.array([(q.position.x, q.position.y, q.position.z) for q in msg.poses]).reshape(-1, 3)
    o = np.array([(q.orientation.x, q.orientation.y, q.orientation.z, q.orientation.w)
                  for q in msg.poses]).reshape(-1, 4)
    return pose_from_pos_quat(p, o)


def _wait_graph(client: _Client, config: TrialConfig, graph: _Graph) -> None:
    """Until every server of the run is up; RuntimeError naming what is missing."""
    needed = {"/sim/reset_scene": client.reset.service_is_ready,
              "/sqpd/run_task": client.run.server_is_ready,
              "/sqpd/execute_push": client.push.server_is_ready}
    if config.planner != "random":
        needed["/sqpd/predict_push"] = client.predict.service_is_ready
    for name, ready in needed.items():
        if not client.spin_until(lambda r=ready: r() or bool(graph.dead()),
                                 config.graph_timeout) or graph.dead():
            raise RuntimeError(f"{name} did not come up within {config.graph_timeout} s "
                               f"(exited: {graph.dead()}); logs in {config.run_dir}")


@dataclass(frozen=True)
class _Truth:
    """The true shapes of a scene (scene order) and the task judged on them."""

    sizes: np.ndarray  # (N, 3) half-extents [m]
    e1: np.ndarray  # (N,)
    e2: np.ndarray  # (N,)
    task: Task


def _true_task(config: TrialConfig, sizes: np.ndarray, e2: np.ndarray) -> Task:
    kind = TASK_KINDS[config.task]
    if kind is TaskKind.MOVING:
        return Task(kind, goals=MOVING_GOALS[:config.objects])
    if kind is TaskKind.SINGULATION:
        return Task(kind)
    goals = (INTERACTIVE_GOAL,) if kind is TaskKind.INTERACTIVE_MOVING else ()
    return Task(kind, goals=goals, target=default_target(kind, sizes, e2))


def _goal(config: TrialConfig, truth: _Truth, before: np.ndarray) -> RunTask.Goal:
    """The trial's RunTask goal; a task with a target names it by its true centre in the
    dropped scene (``before`` (N, 4, 4) [m, base frame])."""
    goals = {"moving": MOVING_GOALS[:config.objects],
             "interactive_moving": (INTERACTIVE_GOAL,)}.get(config.task, ())
    targets = ([] if truth.task.kind in _NO_TARGET
               else [Point(x=float(before[truth.task.target, 0, 3]),
                           y=float(before[truth.task.target, 1, 3]))])
    return RunTask.Goal(task=config.task, goal_positions=[Point(x=x, y=y) for x, y in goals],
                        target_positions=targets, max_steps=config.max_steps,
                        num_samples=config.num_samples, horizon=config.horizon)


def _done(truth: _Truth, poses: np.ndarray, cell: CellGeometry,
          grasp: GraspPlanner | None) -> bool:
    scene = Scene(poses[None], truth.sizes, truth.e1, truth.e2, cell.table_z)
    return task_done(truth.task, poses, scene, cell, grasp)


def grasp_proven(lift: float, before_xy: np.ndarray, after_xy: np.ndarray, target: int) -> bool:
    """Whether an executed grasp is itself a valid grasp of the true state (the module
    docstring): it lifted the target by ``lift`` >= MIN_LIFT [m] and moved no other object more
    than GRASP_UNDISTURBED between the true centres ``before_xy`` and ``after_xy`` (N, 2) [m]."""
    moved = np.delete(np.linalg.norm(after_xy - before_xy, axis=1), target)
    return bool(lift >= MIN_LIFT and not np.any(moved > GRASP_UNDISTURBED))


def _judge(truth: _Truth, reason: str, last_push: np.ndarray, final: np.ndarray,
           cell: CellGeometry, grasp: GraspPlanner | None) -> tuple[str | None, bool, float | None]:
    """A trial's (failure or None, whether the task holds in the true state, the target's lift
    [m] or None) from the planner's stop ``reason`` and the true poses (N, 4, 4) after the last
    push and at the end (the module docstring's criteria)."""
    lift = None
    on_table = objects_on_table(final, cell.table_z, cell)
    if truth.task.kind in GRASP_TASKS:  # judged before the grasp, then lifted
        target = truth.task.target
        lift = float(final[target, 2, 3] - last_push[target, 2, 3])
        proven = grasp_proven(lift, last_push[:, :2, 3], final[:, :2, 3], target)
        holds = on_table and (proven or _done(truth, last_push, cell, grasp))
        done = holds and lift >= MIN_LIFT
    else:
        holds = done = on_table and _done(truth, final, cell, grasp)
    if not on_table:
        return "fell_off", holds, lift
    if reason == "done":
        return (None if done else "not_lifted" if holds else "done_on_perception_only"), holds, lift
    return reason, holds, lift


def _reset(client: _Client, config: TrialConfig, trial: int, cell: CellGeometry,
           grasp: GraspPlanner | None) -> tuple[int, str, _Truth, np.ndarray]:
    """Drop the trial's scene: (seed, object set, true shapes and task, (N, 4, 4) poses)."""
    object_set = config.object_sets[trial % len(config.object_sets)]
    for draw in range(MAX_DRAWS):
        seed = config.seed + trial + DRAW_SEED_STEP * draw
        response = call_service(client.reset, ResetScene.Request(
            object_set=object_set, num_objects=config.objects, seed=seed),
            lambda t: client.executor.spin_once(timeout_sec=t), timeout=120.0,
            resend_after=60.0)
        if not response.success:
            continue
        a = superquadric_arrays(response.objects)
        truth = _Truth(a["sizes"], a["e1"], a["e2"], _true_task(config, a["sizes"], a["e2"]))
        poses = pose_from_pos_quat(a["positions"], a["quaternions"])
        if not _done(truth, poses, cell, grasp) and _solvable(truth, poses, cell, grasp):
            return seed, object_set, truth, poses
    raise RuntimeError(f"trial {trial}: no scene in {MAX_DRAWS} draws where the task does not "
                       "hold already and can be achieved")


def _solvable(truth: _Truth, poses: np.ndarray, cell: CellGeometry,
              grasp: GraspPlanner | None) -> bool:
    """Whether pushes can achieve the task in the dropped scene (poses (N, 4, 4)).

    A grasping task's target must have a valid, executable grasp where it lies with the other
    objects taken away, so that pushing its neighbours aside can free one. Without the rule most
    draws of the libraries' objects give a target no 7 cm gripper can hold in any pose (the
    largest of 3 objects is mostly a 7.2-8.8 cm cylinder); the paper's large object, a flat box
    pushed over the table edge and grasped there, needs fingers below the table top, which the
    executor's safety envelope and the grasp check's table model rule out. Other tasks: True.
    """
    if truth.task.kind not in GRASP_TASKS:
        return True
    if grasp is None:
        raise ValueError(f"task {truth.task.kind} needs a GraspPlanner")
    t = truth.task.target
    alone = Scene(poses[None, t:t + 1], truth.sizes[t:t + 1], truth.e1[t:t + 1],
                  truth.e2[t:t + 1], cell.table_z)
    return bool(grasp.terminal_cost(alone, 0, executable=True)[0] == 0.0)


def _matched_error_cm(a: np.ndarray, b: np.ndarray) -> float | None:
    """Mean xy distance [cm] of Hungarian-matched centres of poses (N, 4, 4) / (M, 4, 4)."""
    if len(a) == 0 or len(b) == 0:
        return None
    d = np.linalg.norm(a[:, None, :2, 3] - b[None, :, :2, 3], axis=-1)
    rows, cols = linear_sum_assignment(d)
    return float(100 * d[rows, cols].mean())


def _objects_poses(objects) -> np.ndarray:
    a = superquadric_arrays(objects)
    return pose_from_pos_quat(a["positions"], a["quaternions"])


def _run_goal(client: _Client, config: TrialConfig, truth: _Truth, before: np.ndarray
              ) -> tuple[RunTask.Result, int, list[dict], np.ndarray]:
    """Send the goal, record every step's feedback; (result, goal status, steps, and the true
    poses (N, 4, 4) after the last push: ``before`` when none ran)."""
    steps: list[dict] = []
    truth_before = [before]

    def on_feedback(msg) -> None:
        fb = msg.feedback
        after = _pose_array(client.truth[-1]) if client.truth else before
        steps.append({**{name: float(getattr(fb, name)) for name in STEP_TIMES},
                      "step": int(fb.step), "cost": float(fb.best_cost),
                      "push": [round(v, 4) for v in (fb.chosen_push.start.x, fb.chosen_push.start.y,
                                                     fb.chosen_push.start.z, fb.chosen_push.yaw)],
                      "perception_error_cm": _matched_error_cm(
                          _objects_poses(fb.observed_objects), truth_before[-1]),
                      "prediction_error_cm": _matched_error_cm(
                          _objects_poses(fb.predicted_objects), after),
                      "observed_count": len(fb.observed_objects),
                      "true_xyz_after": after[:, :3, 3].round(4).tolist()})
        truth_before.append(after)

    sent = client.run.send_goal_async(_goal(config, truth, before),
                                      feedback_callback=on_feedback)
    if not client.spin_until(sent.done, 60.0) or not sent.result().accepted:
        raise RuntimeError("mpc_planner did not accept the RunTask goal")
    result = sent.result().get_result_async()
    await_result(client, result, config.trial_timeout)
    answer = result.result()
    client.spin_until(lambda: False, 0.2)  # the last feedback, if it trails the result
    return answer.result, int(answer.status), steps, truth_before[-1]


def await_result(client: _Client, result: Future, timeout: float) -> None:
    """Spin until the RunTask ``result`` future is done; RuntimeError when ``timeout`` [s, wall]
    passes first, or at once when the ``/sqpd/run_task`` server leaves the graph (a dead
    mpc_planner: DDS drops its endpoints when the participant's lease expires) instead of
    waiting out the timeout."""
    if not client.spin_until(lambda: result.done() or not client.run.server_is_ready(), timeout):
        raise RuntimeError(f"no RunTask result within {timeout} s")
    if not result.done():
        client.spin_until(result.done, 1.0)  # a result that raced the server's exit
    if not result.done():
        raise RuntimeError("the /sqpd/run_task server (mpc_planner) left the graph before its "
                           "result: the run is lost")


def _trial(client: _Client, config: TrialConfig, trial: int, cell: CellGeometry,
           grasp: GraspPlanner | None) -> dict:
    """One trial, judged on the ground truth (see the module docstring)."""
    seed, object_set, truth, before = _reset(client, config, trial, cell, grasp)
    wall0, sim0 = time.monotonic(), client.now_s()
    result, status, steps, last_push = _run_goal(client, config, truth, before)
    wall_s, sim_end = time.monotonic() - wall0, client.now_s()
    final = client.truth_after(sim_end, 60.0)
    failure, holds, lift = _judge(truth, result.reason, last_push, final, cell, grasp)
    return {"trial": trial, "seed": seed, "object_set": object_set, "success": failure is None,
            "failure": failure, "reason": result.reason, "message": result.message,
            "status": status, "steps": int(result.steps), "true_task_holds": bool(holds),
            "target_lift_m": None if lift is None else round(lift, 4),
            "wall_s": wall_s, "sim_s": sim_end - sim0,
            "real_time_factor": (sim_end - sim0) / wall_s if wall_s > 0 else None,
            "final_true_xy": final[:, :2, 3].round(4).tolist(),
            "final_true_poses": final.round(5).tolist(),
            "true_objects": _scene_summary(before, truth.sizes, truth.e1, truth.e2),
            "true_target": truth.task.target if truth.task.kind not in _NO_TARGET else None,
            "final_observed": _scene_summary(**_observed(result.final_objects)),
            "step_records": steps}


#: Tasks without a target object.
_NO_TARGET = (TaskKind.MOVING, TaskKind.SINGULATION)


def _observed(objects) -> dict[str, np.ndarray]:
    """The arguments of :func:`_scene_summary` from Superquadric messages."""
    a = superquadric_arrays(objects)
    return {"poses": pose_from_pos_quat(a["positions"], a["quaternions"]), "sizes": a["sizes"],
            "e1": a["e1"], "e2": a["e2"]}


def _scene_summary(poses: np.ndarray, sizes: np.ndarray, e1: np.ndarray,
                   e2: np.ndarray) -> list[dict]:
    """Per object of poses (N, 4, 4) [m, base frame], half-extents (N, 3) [m] and exponents
    (N,): centre ``xyz`` [m], ``size`` [m], ``e`` (e1, e2) and ``up`` (the base-z component of
    each body axis: a tipped object shows it), rounded for the JSON."""
    return [{"xyz": poses[i, :3, 3].round(4).tolist(), "size": sizes[i].round(4).tolist(),
             "e": [round(float(e1[i]), 3), round(float(e2[i]), 3)],
             "up": poses[i, 2, :3].round(3).tolist()} for i in range(len(sizes))]


def summarize(config: TrialConfig, records: list[dict]) -> dict:
    """The report of :func:`run_trials` from its trial records."""
    steps = [s for r in records for s in r["step_records"]]
    successes = sum(r["success"] for r in records)

    def stats(values: list) -> dict:
        v = np.array([x for x in values if x is not None], dtype=np.float64)
        if len(v) == 0:
            return {"p50": None, "mean": None, "n": 0}
        return {"p50": float(np.median(v)), "mean": float(v.mean()), "n": len(v)}

    return {
        "task": config.task, "planner": config.planner, "trials": len(records),
        "successes": successes, "success_rate": successes / len(records),
        "mean_steps": float(np.mean([r["steps"] for r in records])),
        "mean_steps_successful": (float(np.mean([r["steps"] for r in records if r["success"]]))
                                  if successes else None),
        "plan_time_ms_p50": stats([s["plan_ms"] for s in steps])["p50"],
        "failures": dict(Counter(r["failure"] for r in records if not r["success"])),
        "planner_reasons": dict(Counter(r["reason"] for r in records)),
        "step_time_ms": {name: stats([s[name] for s in steps]) for name in STEP_TIMES},
        "perception_error_cm": stats([s["perception_error_cm"] for s in steps]),
        "prediction_error_cm": stats([s["prediction_error_cm"] for s in steps]),
        "wall_s_per_trial": [r["wall_s"] for r in records],
        "real_time_factor": stats([r["real_time_factor"] for r in records]),
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(config).items()},
        "trial_records": records,
    }


def run_trials(config: TrialConfig) -> dict:
    """Bring the graph up, run every trial, bring it down; the report (see :func:`summarize`).

    Without ROS_DOMAIN_ID in the environment the run takes its own domain (1 + pid mod 232,
    localhost only), so it never shares a graph with another run or a test.
    """
    domain = use_own_domain()
    config.run_dir.mkdir(parents=True, exist_ok=True)
    # Taken before the trials: the commit and tree state the nodes start from.
    provenance = run_record(data={"run_dir": config.run_dir}, seed=config.seed)
    cell = CellGeometry()
    grasp = GraspPlanner(GraspConfig()) if TASK_KINDS[config.task] in GRASP_TASKS else None
    graph = _Graph()
    context = driver_context()
    client = None
    records: list[dict] = []
    try:
        _start_graph(config, graph)
        client = _Client(context)
        _wait_graph(client, config, graph)
        for trial in tqdm(range(config.trials), desc=f"{config.task} / {config.planner}",
                          unit="trial"):
            records.append(_trial(client, config, trial, cell, grasp))
            if graph.dead():
                raise RuntimeError(f"nodes exited: {graph.dead()}; logs in {config.run_dir}")
    finally:
        if client is not None:
            client.destroy()
        rclpy.try_shutdown(context=context)
        graph.stop()
    report = summarize(config, records)
    report["ros_domain_id"] = domain
    report["provenance"] = provenance
    return report
