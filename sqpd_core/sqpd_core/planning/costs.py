"""Task costs on predicted object poses and task-success predicates on observed ones.

Tasks (appendix D.3, E.4):

- moving: every object to an xy goal. With labelled goals object i goes to goal i; unlabelled,
  objects are assigned to goals by the Hungarian method (scipy ``linear_sum_assignment``) on the
  squared xy distances. Cost: the mean squared xy distance of the assigned pairs [m^2] (x and y).
  Success: their mean distance below ``goal_tolerance`` (5 cm, the paper's criterion).
- singulation: every pair of objects at least ``tau`` = 0.20 m apart (xy of the centres). Cost:
  the sum over pairs of max(tau - d_ij, 0) [m], zero exactly at success and decreasing with the
  separation of every too-close pair (the reference's min over pairs is flat in all but one).
- grasping in clutter / grasping a large object: eq. 14 via :class:`GraspPlanner` (0 when the
  target has a collision-free, kinematically feasible grasp, else 1), evaluated after every
  step of a sequence; a sequence's cost is min over steps t (1-based) of q(s_t) +
  ``grasp_step_penalty`` * t, so an earlier success is preferred. Success: a valid grasp exists.
- interactive moving (eq. 16): ||t_target - t_d||^2 with t_d = (goal x, goal y, t_0,z). The
  dynamics are planar, so the predicted target height stays t_0,z and the cost is the squared
  xy distance [m^2]. The target is never pushed (the MPC leaves it out of the candidates), so
  eq. 16 is flat for every push that does not reach it; ``staging_weight`` times the squared
  :func:`staging_gap` (how far the nearest other object is from the point behind the target,
  away from the goal, where it would touch the target) is added, so such a push brings an
  object into place to push the target next. Success: the distance below ``goal_tolerance``.

Workspace constraint: a sequence whose predicted object centres leave the cell's workspace
footprint (CellGeometry.workspace_bounds, x and y) or sink below the table top at any step gets
an infinite cost. The same check on the observed state is :func:`objects_on_table`; a scene that
fails it is a failed trial, whatever the task. With an ``edge_margin`` m (the MPC's), a sequence
is also infeasible where it brings an object centre nearer than m to the footprint's boundary,
or further out than it was where it is that near already (:func:`edge_advance`): a centre on the
boundary is an object half over the table edge (in the simulated cell the table even ends 6 mm
inside the workspace in x), and a mispredicted push or a tie of costs (every push of a task
already achieved costs 0, and the first candidate, +x, wins) then drives it off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from scipy.optimize import linear_sum_assignment

from sqpd_core.cell import CellGeometry
from sqpd_core.data.objects import shape_class_from_exponents
from sqpd_core.planning.grasp import GraspPlanner
from sqpd_core.planning.gripper import Scene
from sqpd_core.planning.push_sampler import paired_support


class TaskKind(StrEnum):
    """The pushing tasks of appendix D.3 and E.4."""

    MOVING = "moving"
    SINGULATION = "singulation"
    GRASP_CLUTTER = "grasp_clutter"
    GRASP_LARGE = "grasp_large"
    INTERACTIVE_MOVING = "interactive_moving"


GRASP_TASKS = (TaskKind.GRASP_CLUTTER, TaskKind.GRASP_LARGE)


@dataclass(frozen=True)
class Task:
    """One task instance."""

    kind: TaskKind
    goals: tuple[tuple[float, float], ...] = ()  # xy goals, base frame [m]
    labelled: bool = False  # moving: goal i belongs to object i (else Hungarian assignment)
    target: int = 0  # grasping / interactive moving: the target object's index
    tau: float = 0.20  # singulation: smallest allowed centre distance [m]
    goal_tolerance: float = 0.05  # moving / interactive moving: success distance [m]
    grasp_step_penalty: float = 0.01  # grasping: cost per push until a grasp is valid [-]
    #: interactive moving: weight of the squared staging gap [m^2] added to eq. 16 (the
    #: module docstring) [-]; 0 = eq. 16 alone.
    staging_weight: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.kind, TaskKind):
            raise ValueError(f"kind must be a TaskKind, got {self.kind!r}")
        if not all(len(g) == 2 and all(map(math.isfinite, g)) for g in self.goals):
            raise ValueError(f"goals must be finite (x, y) pairs [m], got {self.goals}")
        if self.kind is TaskKind.MOVING and not self.goals:
            raise ValueError("a moving task needs at least one goal")
        if self.kind is TaskKind.INTERACTIVE_MOVING and len(self.goals) != 1:
            raise ValueError(f"interactive moving needs exactly one goal, got {self.goals}")
        if self.target < 0:
            raise ValueError(f"target must be an object index >= 0, got {self.target}")
        for name in ("tau", "goal_tolerance"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be finite and > 0 [m], got {getattr(self, name)}")
        if not (math.isfinite(self.staging_weight) and self.staging_weight >= 0):
            raise ValueError(f"staging_weight must be finite and >= 0, got "
                             f"{self.staging_weight}")
        if not (math.isfinite(self.grasp_step_penalty) and 0 <= self.grasp_step_penalty < 1):
            raise ValueError(f"grasp_step_penalty must be in [0, 1), got "
                             f"{self.grasp_step_penalty}")

    @property
    def default_horizon(self) -> int:
        """Pushes per sequence of appendix D.3 / E.4: 3 for grasping, else 1."""
        return 3 if self.kind in GRASP_TASKS else 1

    @property
    def goal_array(self) -> np.ndarray:
        """(G, 2) float64 goals [m], base frame."""
        return np.array(self.goals, dtype=np.float64).reshape(-1, 2)


def goal_assignment(xy: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hungarian assignment of objects to goals minimising the summed squared xy distance.

    Args:
        xy: (N, 2) float64 object centres [m]. goals: (G, 2) float64 goals [m].

    Returns:
        ``(objects, goal_indices)``: (min(N, G),) int64 each, the assigned pairs.
    """
    cost = np.sum((xy[:, None, :] - goals[None, :, :]) ** 2, axis=-1)
    rows, cols = linear_sum_assignment(cost)
    return rows.astype(np.int64), cols.astype(np.int64)


def _assigned_squares(xy: np.ndarray, task: Task) -> np.ndarray:
    """(M, P) float64 squared xy distances [m^2] of the P object-goal pairs of each of M scenes
    with centres ``xy`` (M, N, 2)."""
    goals = task.goal_array
    if task.labelled:
        if len(goals) != xy.shape[1]:
            raise ValueError(f"labelled goals: {len(goals)} goals for {xy.shape[1]} objects")
        return np.sum((xy - goals[None]) ** 2, axis=-1)
    out = np.empty((len(xy), min(xy.shape[1], len(goals))))
    for m, scene in enumerate(xy):
        rows, cols = goal_assignment(scene, goals)
        out[m] = np.sum((scene[rows] - goals[cols]) ** 2, axis=-1)
    return out


def moving_cost(poses: np.ndarray, task: Task) -> np.ndarray:
    """Mean squared xy distance to the (assigned) goals of the terminal poses.

    Args:
        poses: (K, H, N, 4, 4) float64 predicted poses, base frame.

    Returns:
        (K,) float64 [m^2].
    """
    return _assigned_squares(poses[:, -1, :, :2, 3], task).mean(axis=1)


def pair_distances(xy: np.ndarray) -> np.ndarray:
    """(..., P) float64 xy distances [m] of the N (N - 1) / 2 object pairs i < j of (..., N, 2)."""
    i, j = np.triu_indices(xy.shape[-2], k=1)
    return np.linalg.norm(xy[..., i, :] - xy[..., j, :], axis=-1)


def singulation_cost(poses: np.ndarray, tau: float) -> np.ndarray:
    """Sum over pairs of max(tau - d_ij, 0) at the terminal poses.

    Args:
        poses: (K, H, N, 4, 4) float64 predicted poses, base frame. tau: [m].

    Returns:
        (K,) float64 [m]; 0 for a single object.
    """
    return np.maximum(tau - pair_distances(poses[:, -1, :, :2, 3]), 0.0).sum(axis=-1)


def interactive_moving_cost(poses: np.ndarray, target: int, goal: np.ndarray) -> np.ndarray:
    """Eq. 16 on the terminal poses (the planar dynamics keep the target's height).

    Args:
        poses: (K, H, N, 4, 4) float64 predicted poses, base frame. goal: (2,) float64 xy [m].

    Returns:
        (K,) float64 [m^2].
    """
    return np.sum((poses[:, -1, target, :2, 3] - goal) ** 2, axis=-1)


def _supports(poses: np.ndarray, scene: Scene, shape_class: np.ndarray, index: np.ndarray,
              direction: np.ndarray) -> np.ndarray:
    """(K, M) float64 [m]: the support distance of object ``index[m]``'s footprint in scene k
    along ``direction[k, m]`` (K, M, 2 unit vectors, xy), for poses (K, N, 4, 4) (boxes and
    cylinders of the scene's sizes and the (N,) ``shape_class``,
    ``push_sampler.paired_support``)."""
    k_count, m = direction.shape[:2]
    return paired_support(poses[:, index].reshape(-1, 4, 4),
                          np.tile(scene.sizes[index], (k_count, 1)),
                          np.tile(shape_class[index], k_count),
                          direction.reshape(-1, 2)).reshape(k_count, m)


def staging_gap(poses: np.ndarray, scene: Scene, target: int, goal: np.ndarray) -> np.ndarray:
    """How far the nearest other object is from where it would push the target to its goal:
    the point behind the target, away from the goal, at which its footprint touches the
    target's (interactive moving, the module docstring).

    Args:
        poses: (K, N, 4, 4) float64 object poses, base frame.
        scene: the shapes (its ``poses`` are not used).
        target: the target's index. goal: (2,) float64 xy [m].

    Returns:
        (K,) float64 xy distance [m]; inf for a lone target.
    """
    others = np.delete(np.arange(poses.shape[1]), target)
    if len(others) == 0:
        return np.full(len(poses), np.inf)
    centres = poses[..., :2, 3]  # (K, N, 2)
    toward = goal[None] - centres[:, target]  # (K, 2)
    toward /= np.maximum(np.linalg.norm(toward, axis=-1), 1e-9)[:, None]
    shape_class = shape_class_from_exponents(scene.e1, scene.e2)
    u = np.broadcast_to(toward[:, None], (len(poses), len(others), 2))
    reach = (_supports(poses, scene, shape_class, np.array([target]), -toward[:, None])
             + _supports(poses, scene, shape_class, others, u))  # (K, M)
    stage = centres[:, target, None] - u * reach[..., None]  # (K, M, 2)
    return np.min(np.linalg.norm(centres[:, others] - stage, axis=-1), axis=1)


def within_workspace(poses: np.ndarray, table_z: float, cell: CellGeometry) -> np.ndarray:
    """Whether object centres are inside the workspace footprint and not below the table.

    Args:
        poses: (..., N, 4, 4) float64 object poses, base frame.

    Returns:
        (...,) bool, True where every object of the scene is.
    """
    (x0, x1), (y0, y1), _ = cell.workspace_bounds
    x, y, z = poses[..., 0, 3], poses[..., 1, 3], poses[..., 2, 3]
    ok = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1) & (z >= table_z)
    return np.asarray(ok.all(axis=-1))


#: Outward motion of a centre within the edge margin that still counts as standing still [m]
#: (the models move an untouched object by a few mm).
EDGE_TOLERANCE = 0.005


def edge_advance(poses: np.ndarray, start: np.ndarray, cell: CellGeometry,
                 margin: float) -> np.ndarray:
    """How much nearer than ``margin`` to the workspace footprint's boundary each object centre
    got, beyond where it started.

    Args:
        poses: (..., N, 4, 4) float64 object poses, base frame. start: (N, 4, 4) float64 the
            poses the sequence started from. margin: [m], >= 0.

    Returns:
        (..., N) float64 [m]: per object, the largest over x and y of the intrusion into the
        margin band (0 outside it) at ``poses`` minus that at ``start``.
    """
    (x0, x1), (y0, y1), _ = cell.workspace_bounds

    def intrusion(xy: np.ndarray) -> np.ndarray:
        x, y = xy[..., 0], xy[..., 1]
        return np.stack([np.maximum.reduce([x0 + margin - x, x - (x1 - margin), 0 * x]),
                         np.maximum.reduce([y0 + margin - y, y - (y1 - margin), 0 * y])],
                        axis=-1)  # (..., N, 2)

    return np.max(intrusion(poses[..., :2, 3]) - intrusion(start[:, :2, 3]), axis=-1)


def task_cost(task: Task, poses: np.ndarray, scene: Scene, cell: CellGeometry,
              planner: GraspPlanner | None = None, start: np.ndarray | None = None,
              edge_margin: float = 0.0) -> np.ndarray:
    """Cost of K predicted sequences, infinite where the workspace constraint is broken.

    Args:
        task: the task.
        poses: (K, H, N, 4, 4) float64 predicted poses after each push, base frame.
        scene: the shapes and table (its ``poses`` are not used).
        cell: the workspace.
        planner: required for the grasping tasks.
        start: (N, 4, 4) float64 poses the sequences start from; with ``edge_margin`` > 0 a
            sequence is infeasible where :func:`edge_advance` exceeds ``EDGE_TOLERANCE``.
        edge_margin: [m], 0 = off (see the module docstring).

    Returns:
        (K,) float64 costs (units of the task's cost, see the module docstring).
    """
    k_count, horizon = poses.shape[:2]
    if task.kind is TaskKind.MOVING:
        cost = moving_cost(poses, task)
    elif task.kind is TaskKind.SINGULATION:
        cost = singulation_cost(poses, task.tau)
    elif task.kind is TaskKind.INTERACTIVE_MOVING:
        cost = interactive_moving_cost(poses, task.target, task.goal_array[0])
        if task.staging_weight > 0 and poses.shape[2] > 1:
            gap = staging_gap(poses[:, -1], scene, task.target, task.goal_array[0])
            cost = cost + task.staging_weight * gap ** 2
    else:
        if planner is None:
            raise ValueError(f"task {task.kind} needs a GraspPlanner")
        cost = np.full(k_count, 1.0 + task.grasp_step_penalty * horizon)
        open_ = np.ones(k_count, dtype=bool)  # no valid grasp found at an earlier step
        for step in range(horizon):
            # A sequence cut before this step repeats its last state: nothing new to test.
            fresh = open_ & ((step == 0) | np.any(poses[:, step] != poses[:, step - 1],
                                                  axis=(1, 2, 3)))
            rows = np.flatnonzero(fresh)
            if len(rows) == 0:
                continue
            batch = Scene(poses[rows, step], scene.sizes, scene.e1, scene.e2, scene.table_z)
            done = planner.terminal_cost(batch, task.target) == 0.0
            cost[rows[done]] = task.grasp_step_penalty * (step + 1)
            open_[rows[done]] = False
    feasible = within_workspace(poses, scene.table_z, cell).all(axis=1)
    if edge_margin > 0:
        if start is None:
            raise ValueError("an edge_margin needs the start poses")
        feasible &= ~np.any(edge_advance(poses, start, cell, edge_margin) > EDGE_TOLERANCE,
                            axis=(1, 2))
    return np.where(feasible, cost, np.inf)


def objects_on_table(poses: np.ndarray, table_z: float, cell: CellGeometry) -> bool:
    """Whether every observed object is still on the table, inside the workspace.

    Args:
        poses: (N, 4, 4) float64 observed poses, base frame.
    """
    return bool(within_workspace(poses, table_z, cell))


def task_done(task: Task, poses: np.ndarray, scene: Scene, cell: CellGeometry,
              planner: GraspPlanner | None = None) -> bool:
    """Whether the task is achieved in an observed (true) state.

    A scene with an object off the table / outside the workspace is never done. The step limit
    of a trial is the caller's and never makes a trial a success.

    Args:
        task: the task.
        poses: (N, 4, 4) float64 observed object poses, base frame.
        scene: the observed shapes and table (its ``poses`` are not used).
        cell: the workspace.
        planner: required for the grasping tasks (done: a grasp that can be carried out,
            :meth:`GraspPlanner.best_grasps` with ``executable``).
    """
    if not objects_on_table(poses, scene.table_z, cell):
        return False
    xy = poses[:, :2, 3]
    if task.kind is TaskKind.MOVING:
        distances = np.sqrt(_assigned_squares(xy[None], task)[0])
        return bool(distances.mean() < task.goal_tolerance)
    if task.kind is TaskKind.SINGULATION:
        return bool(np.all(pair_distances(xy) >= task.tau))
    if task.kind is TaskKind.INTERACTIVE_MOVING:
        return bool(np.linalg.norm(xy[task.target] - task.goal_array[0]) < task.goal_tolerance)
    if planner is None:
        raise ValueError(f"task {task.kind} needs a GraspPlanner")
    observed = Scene(poses[None], scene.sizes, scene.e1, scene.e2, scene.table_z)
    return bool(planner.terminal_cost(observed, task.target, executable=True)[0] == 0.0)
