"""RunTask goals -> sqpd_core tasks, and object identity across observations.

Pure data handling (no rclpy.init): :func:`parse_goal` checks a RunTask goal against the
planner's limits and the cell (:class:`GoalError` says what is wrong); :func:`build_task` makes
the sqpd_core :class:`~sqpd_core.planning.costs.Task` once the first observation is in, and
:func:`associate` keeps the objects' identities from one observation to the next.

Object identity: recognition numbers its objects anew in every cloud, so ``Superquadric.id``
only names an object within one message. The planner's *tracked order* is the order of the first
observation of a goal (moving with ``target_ids``: the targets first, in goal order);
``target_ids`` are ids of that first observation; a ``target_positions`` entry names the target
by where it lies instead (:func:`locate_target`: the observed object nearest it, within
``TARGET_GATE_XY``), which stays valid from one cloud to the next. Every later observation is
put in tracked order by the Hungarian assignment (minimum summed squared xy distance) between
its objects and where the previous step's prediction put the tracked objects (the chosen push's
predicted poses; the observed ones for a planner without a model). An observation with another
number of objects than the last one cannot be put in tracked order (an object fell off, or
segmentation merged or split objects). The tasks with one target and no other identities
(grasping, interactive moving) then only need the target: :func:`find_target` takes the observed
object nearest to where the target is expected, within ``TARGET_GATE_XY`` of it and with every
sorted half-extent within ``TARGET_GATE_SIZE`` of the target's at the start (a target merged
with a neighbour, or split, is not taken), and the other objects keep their observed order.
Where no object passes, or the task needs every identity (moving with target_ids), the planner
waits for the next observation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sqpd_core.cell import CellGeometry
from sqpd_core.planning.costs import Task, TaskKind, goal_assignment
from sqpd_interfaces.action import RunTask
from sqpd_ros.task_command import TASKS

#: Farthest an observed object may lie from where the target is expected and still be it [m]
#: (the predicted target position; SQPD-Net's position error is about 1 cm p50 on pushed
#: objects, the recognised centre's about 1 cm).
TARGET_GATE_XY = 0.05
#: Largest change of any sorted half-extent of the recognised target from its first
#: observation [m] (recognised sizes vary by a few mm from cloud to cloud).
TARGET_GATE_SIZE = 0.015

#: RunTask.task names (their owner is task_command.TASKS) -> the core's task kinds.
TASK_KINDS = dict(zip(TASKS, (TaskKind.MOVING, TaskKind.SINGULATION, TaskKind.GRASP_CLUTTER,
                              TaskKind.GRASP_LARGE, TaskKind.INTERACTIVE_MOVING), strict=True))
#: Largest singulation distance a goal may ask for [m] (the workspace is 0.512 m square).
MAX_TAU = 0.5


class GoalError(ValueError):
    """A RunTask goal the planner refuses; ``str(error)`` is the reason."""


class TargetNotFoundError(GoalError):
    """No object of the first observation lies where the goal's ``target_positions`` says."""


@dataclass(frozen=True)
class GoalLimits:
    """What the planner accepts and its defaults for the 0 fields of a goal."""

    default_steps: int = 10  # max_steps of a goal that says 0 (appendix D.3: 10 steps)
    max_steps: int = 100  # largest max_steps accepted
    default_samples: int = 100  # num_samples of a goal that says 0 (appendix D.3: 100)
    max_samples: int = 2000  # largest num_samples accepted
    max_horizon: int = 5  # largest horizon accepted

    def __post_init__(self) -> None:
        if not 1 <= self.default_steps <= self.max_steps:
            raise ValueError(f"default_steps must be in [1, max_steps = {self.max_steps}], "
                             f"got {self.default_steps}")
        if not 1 <= self.default_samples <= self.max_samples:
            raise ValueError(f"default_samples must be in [1, max_samples = "
                             f"{self.max_samples}], got {self.default_samples}")
        if self.max_horizon < 1:
            raise ValueError(f"max_horizon must be >= 1, got {self.max_horizon}")


@dataclass(frozen=True)
class GoalSpec:
    """A checked RunTask goal.

    Attributes:
        kind: the task. goals: xy goals [m], base frame. target_ids: ids in the first
        observation (empty = the task's default). target_xy: where the target lies, xy [m],
        base frame (None = target_ids or the task's default). tau: singulation distance [m].
        max_steps: pushes before the trial fails. num_samples: K. horizon: H (0 = the task's).
    """

    kind: TaskKind
    goals: tuple[tuple[float, float], ...]
    target_ids: tuple[int, ...]
    target_xy: tuple[float, float] | None
    tau: float
    max_steps: int
    num_samples: int
    horizon: int


def parse_goal(goal: RunTask.Goal, limits: GoalLimits, cell: CellGeometry) -> GoalSpec:
    """Check a RunTask goal.

    Raises:
        GoalError: an unknown task; goals that are not finite, outside the workspace footprint,
            missing or not wanted by the task; target_ids repeated or not matching the goals;
            target_positions not finite, outside the workspace footprint, more than one, with
            target_ids or for a task without a target; tau, max_steps, num_samples or horizon
            out of range.
    """
    if goal.task not in TASK_KINDS:
        raise GoalError(f"task {goal.task!r} unknown; one of {', '.join(TASK_KINDS)}")
    kind = TASK_KINDS[goal.task]
    goals = tuple((float(p.x), float(p.y)) for p in goal.goal_positions)
    if not all(math.isfinite(v) for p in goal.goal_positions for v in (p.x, p.y, p.z)):
        raise GoalError(f"goal_positions must be finite, got {list(goals)}")
    (x0, x1), (y0, y1), _ = cell.workspace_bounds
    for x, y in goals:
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            raise GoalError(f"goal ({x:.3f}, {y:.3f}) m is outside the workspace x in "
                            f"[{x0:.3f}, {x1:.3f}], y in [{y0:.3f}, {y1:.3f}]")
    wanted = {TaskKind.MOVING: "at least one", TaskKind.INTERACTIVE_MOVING: "exactly one"}
    if kind not in wanted and goals:
        raise GoalError(f"{goal.task} takes no goal_positions, got {len(goals)}")
    if kind is TaskKind.MOVING and not goals:
        raise GoalError("moving needs at least one goal position")
    if kind is TaskKind.INTERACTIVE_MOVING and len(goals) != 1:
        raise GoalError(f"interactive_moving needs exactly one goal position, got {len(goals)}")
    targets = tuple(int(i) for i in goal.target_ids)
    _check_targets(goal.task, kind, targets, len(goals))
    target_xy = _target_xy(goal, kind, bool(targets), cell)
    tau = float(goal.tau)
    if kind is TaskKind.SINGULATION:
        if not (math.isfinite(tau) and 0.0 <= tau <= MAX_TAU):
            raise GoalError(f"tau must be in [0, {MAX_TAU}] m (0 = 0.20), got {tau}")
    elif tau != 0.0:
        raise GoalError(f"tau is for singulation only, got {tau} for {goal.task}")
    for name, value, top in (("max_steps", goal.max_steps, limits.max_steps),
                             ("num_samples", goal.num_samples, limits.max_samples),
                             ("horizon", goal.horizon, limits.max_horizon)):
        if value > top:
            raise GoalError(f"{name} = {value} exceeds the planner's limit of {top}")
    return GoalSpec(kind=kind, goals=goals, target_ids=targets, target_xy=target_xy,
                    tau=tau or Task.tau,
                    max_steps=goal.max_steps or limits.default_steps,
                    num_samples=goal.num_samples or limits.default_samples,
                    horizon=int(goal.horizon))


def _check_targets(name: str, kind: TaskKind, targets: tuple[int, ...], num_goals: int) -> None:
    """GoalError unless ``targets`` suit the task (see :func:`parse_goal`)."""
    if len(set(targets)) != len(targets):
        raise GoalError(f"target_ids repeat an object: {list(targets)}")
    if kind is TaskKind.SINGULATION and targets:
        raise GoalError(f"singulation takes no target_ids, got {list(targets)}")
    if kind is TaskKind.MOVING and targets and len(targets) != num_goals:
        raise GoalError(f"moving: {len(targets)} target_ids for {num_goals} goal positions; "
                        "give one target per goal, or none (each object to its nearest goal)")
    if kind not in (TaskKind.MOVING, TaskKind.SINGULATION) and len(targets) > 1:
        raise GoalError(f"{name} has one target object, got target_ids {list(targets)}")


def _target_xy(goal: RunTask.Goal, kind: TaskKind, has_ids: bool,
               cell: CellGeometry) -> tuple[float, float] | None:
    """The checked ``target_positions`` entry of a goal, or None (see :func:`parse_goal`)."""
    points = goal.target_positions
    if not points:
        return None
    if kind in (TaskKind.MOVING, TaskKind.SINGULATION):
        raise GoalError(f"{goal.task} takes no target_positions (moving names its objects with "
                        "target_ids)")
    if len(points) > 1:
        raise GoalError(f"{goal.task} has one target object, got {len(points)} target_positions")
    if has_ids:
        raise GoalError("give the target by target_ids or by target_positions, not both")
    x, y = float(points[0].x), float(points[0].y)
    (x0, x1), (y0, y1), _ = cell.workspace_bounds
    if not (math.isfinite(x) and math.isfinite(y) and x0 <= x <= x1 and y0 <= y <= y1):
        raise GoalError(f"target position ({x}, {y}) m must be finite and inside the workspace "
                        f"x in [{x0:.3f}, {x1:.3f}], y in [{y0:.3f}, {y1:.3f}]")
    return x, y


def locate_target(observed_xy: np.ndarray, target_xy: tuple[float, float]) -> int:
    """The observed object a goal's target position names: the nearest to it.

    Args:
        observed_xy: (N, 2) float64 centres of the first observation [m], base frame.
        target_xy: where the target lies [m], base frame.

    Raises:
        TargetNotFoundError: the nearest centre is farther than ``TARGET_GATE_XY`` from it.
    """
    distance = np.linalg.norm(observed_xy - np.asarray(target_xy), axis=-1)
    nearest = int(np.argmin(distance))
    if distance[nearest] > TARGET_GATE_XY:
        raise TargetNotFoundError(
            f"no observed object within {TARGET_GATE_XY} m of the target position "
            f"({target_xy[0]:.3f}, {target_xy[1]:.3f}) m; the nearest centre is "
            f"{distance[nearest]:.3f} m from it")
    return nearest


def default_target(kind: TaskKind, sizes: np.ndarray, e2: np.ndarray) -> int:
    """The target of a task without target_ids, from the observed shapes (N, 3) / (N,):
    interactive moving the smallest object, grasping a large object the largest (volume of the
    bounding box), grasping in clutter the most cylinder-like (largest e2); 0 otherwise."""
    volume = np.prod(sizes, axis=1)
    if kind is TaskKind.INTERACTIVE_MOVING:
        return int(np.argmin(volume))
    if kind is TaskKind.GRASP_LARGE:
        return int(np.argmax(volume))
    if kind is TaskKind.GRASP_CLUTTER:
        return int(np.argmax(e2))
    return 0


def build_task(spec: GoalSpec, ids: np.ndarray, xy: np.ndarray, sizes: np.ndarray,
               e2: np.ndarray) -> tuple[Task, np.ndarray]:
    """The core task and the tracked order of the first observation.

    Args:
        spec: the goal. ids: (N,) int64 Superquadric ids of the first observation, in message
            order. xy: (N, 2) float64 their centres [m], base frame. sizes: (N, 3) float64
            half-extents [m]. e2: (N,) float64.

    Returns:
        ``(task, order)``: ``order`` (N,) int64 message indices in tracked order.

    Raises:
        GoalError: a target id is not in the observation; moving with target_ids where the
            scene has another number of objects than targets (every object needs its goal).
        TargetNotFoundError: no object lies where the goal's target position says.
    """
    index = {int(i): k for k, i in enumerate(ids)}
    missing = [t for t in spec.target_ids if t not in index]
    if missing:
        raise GoalError(f"target_ids {missing} are not among the observed ids {sorted(index)}")
    n = len(ids)
    order = np.arange(n)
    if spec.kind is TaskKind.MOVING:
        if spec.target_ids and len(spec.target_ids) != n:
            raise GoalError(f"moving with target_ids needs a goal for every object: "
                            f"{len(spec.target_ids)} targets, {n} objects observed")
        if spec.target_ids:
            order = np.array([index[t] for t in spec.target_ids])
        return Task(spec.kind, goals=spec.goals, labelled=bool(spec.target_ids)), order
    if spec.kind is TaskKind.SINGULATION:
        return Task(spec.kind, tau=spec.tau), order
    if spec.target_ids:
        target = index[spec.target_ids[0]]
    elif spec.target_xy is not None:
        target = locate_target(xy, spec.target_xy)
    else:
        target = default_target(spec.kind, sizes, e2)
    return Task(spec.kind, goals=spec.goals, target=target), order


def associate(observed_xy: np.ndarray, reference_xy: np.ndarray) -> np.ndarray:
    """Observed objects in tracked order (Hungarian assignment, see the module docstring).

    Args:
        observed_xy: (N, 2) float64 centres of the new observation [m], base frame.
        reference_xy: (N, 2) float64 where the tracked objects are expected [m].

    Returns:
        (N,) int64: entry i is the observed object that is tracked object i.
    """
    if observed_xy.shape != reference_xy.shape:
        raise ValueError(f"{len(observed_xy)} observed objects for {len(reference_xy)} tracked")
    tracked, observed = goal_assignment(reference_xy, observed_xy)
    order = np.empty(len(tracked), dtype=np.int64)
    order[tracked] = observed
    return order


def find_target(observed_xy: np.ndarray, observed_sizes: np.ndarray, expected_xy: np.ndarray,
                target_size: np.ndarray) -> int | None:
    """The observed object that is the target, for an observation with another object count
    (see the module docstring), or None where no object passes the gates.

    Args:
        observed_xy: (M, 2) float64 centres of the new observation [m], base frame.
        observed_sizes: (M, 3) float64 their half-extents [m].
        expected_xy: (2,) float64 where the target is expected [m], base frame.
        target_size: (3,) float64 the target's half-extents at the start [m].
    """
    distance = np.linalg.norm(observed_xy - expected_xy, axis=-1)
    size_change = np.abs(np.sort(observed_sizes, axis=-1) - np.sort(target_size)).max(axis=-1)
    candidates = np.flatnonzero((distance <= TARGET_GATE_XY) & (size_change <= TARGET_GATE_SIZE))
    if len(candidates) == 0:
        return None
    return int(candidates[np.argmin(distance[candidates])])
