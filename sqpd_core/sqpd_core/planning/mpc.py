"""Sampling-based MPC for the pushing tasks (appendix D.3, E.4).

One call of :func:`plan_push` is one MPC step on the recognised scene:

1. The first push of every sequence is drawn from the push candidates of appendix D.1
   (:func:`~sqpd_core.planning.push_sampler.push_candidates`), after the gripper sweep check of
   appendix C.3 (:func:`~sqpd_core.planning.gripper.push_collision`) rejected the colliding ones
   and those starting outside the workspace box (the executor's safety envelope refuses them).
   The object is drawn uniformly among the objects that have a valid candidate (never the target
   in interactive moving), then a candidate uniformly among that object's. With horizon 1 and
   at most K valid candidates, every valid candidate is evaluated once instead.
2. Later pushes (horizon > 1) are object-relative rows drawn on the same grid (object,
   direction, height, standoff index) against the object's *predicted* pose: their standoff is
   the predicted footprint's support plus the sampler's clearance and steps. Each is checked on
   its predicted scene; a sequence is cut before its first colliding push (or one starting
   outside the workspace box). Heights follow the
   sampler's rules, its tipping rule (``tip_ratio``) included, on the predicted pose.
3. All K sequences of a step go through the dynamics model in one batched ``predict`` call.
4. Costs (:mod:`sqpd_core.planning.costs`) on the predicted poses, infinite where the workspace
   constraint is broken or a push brings an object within ``edge_margin`` of the workspace
   boundary (further, where it is that near already);
5. Knock-over rule: a planar model cannot predict tipping, and in the simulated cell slender
   objects (tall cylinders, boxes on edge) knocked by another object fell over in most of the
   closed-loop failures where something toppled. A sequence where a slender object (height above
   ``slender_ratio`` times its smallest footprint half-width) that is not the pushed one is
   predicted to move more than ``contact_motion`` is ruled out while any sequence without that
   has a finite cost (the target of interactive moving is exempt: moving it by contact is the
   task). The best remaining sequence's first push is returned.
6. Stuck rule (``stuck_horizon``, interactive moving only): the target is never pushed, so
   with horizon 1 a push pays off only where an object already lies behind the target; on eq.
   16 alone getting one there takes a push that does not change the cost (the staging term of
   :mod:`~sqpd_core.planning.costs` gives such a push a cost of its own, so fewer steps are
   stuck). When no sequence is predicted to bring
   the cost below the current scene's (by the fraction ``stuck_gain``), the step is planned
   again with one push more per sequence, up to ``stuck_horizon`` pushes, until one is; the
   lowest-cost plan of those rounds is returned. In the closed loop (20 trials each) it raised
   interactive moving from 2 to 4 successes; on moving, where every object can be pushed
   directly and the stuck steps were ones where the hand fits nowhere useful, it gave 9
   against 10, so the other tasks keep their horizon.

Actions are the object-relative rows of the PredictPush contract: (object index, yaw [rad, base
frame], height above the table [m], standoff from the object's centre [m]).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from sqpd_core.cell import CellGeometry
from sqpd_core.dynamics.interface import DynamicsModel, ObjectSet
from sqpd_core.dynamics.rollout import ActionFrame, resolve_pushes
from sqpd_core.planning.costs import Task, TaskKind, task_cost
from sqpd_core.planning.grasp import GraspPlanner, up_axes
from sqpd_core.planning.gripper import CollisionConfig, Scene, push_collision
from sqpd_core.planning.push_sampler import (
    PushSamplerConfig,
    object_tops,
    paired_support,
    push_candidates,
    stable_heights,
)


@dataclass(frozen=True)
class MPCConfig:
    """Settings of one MPC step."""

    num_sequences: int = 100  # K sampled action sequences (appendix D.3)
    horizon: int = 0  # H pushes per sequence; 0 = the task's (1, or 3 for grasping)
    sampler: PushSamplerConfig = field(default_factory=PushSamplerConfig)  # the push grid
    collision: CollisionConfig = field(default_factory=CollisionConfig)  # sweep rejection
    cell: CellGeometry = field(default_factory=CellGeometry)  # workspace constraint
    #: No push may bring an object centre nearer than this to the workspace boundary [m]
    #: (costs.edge_advance; objects are 2-15 cm wide, predictions err by ~1 cm p50).
    edge_margin: float = 0.03
    #: Objects taller than this times their smallest footprint half-width are slender [-]
    #: (step 5 of the module docstring); None turns the knock-over rule off.
    slender_ratio: float | None = 3.0
    #: A slender object predicted to move more than this without being pushed is knocked [m].
    contact_motion: float = 0.01
    #: Longest horizon of the stuck rule (step 6 of the module docstring, interactive moving);
    #: a value not above the step's horizon turns it off [pushes].
    stuck_horizon: int = 3
    #: A step is stuck when its best cost is above (1 - this) times the current scene's [-].
    stuck_gain: float = 0.05

    def __post_init__(self) -> None:
        if self.slender_ratio is not None and not (self.slender_ratio > 0
                                                   and np.isfinite(self.slender_ratio)):
            raise ValueError(f"slender_ratio must be None or finite and > 0, got "
                             f"{self.slender_ratio}")
        if not (self.contact_motion > 0 and np.isfinite(self.contact_motion)):
            raise ValueError(f"contact_motion must be finite and > 0 [m], got "
                             f"{self.contact_motion}")
        if self.num_sequences < 1:
            raise ValueError(f"num_sequences must be >= 1, got {self.num_sequences}")
        if self.horizon < 0:
            raise ValueError(f"horizon must be >= 0 (0 = the task's), got {self.horizon}")
        if self.stuck_horizon < 0:
            raise ValueError(f"stuck_horizon must be >= 0, got {self.stuck_horizon}")
        if not 0 <= self.stuck_gain < 1:
            raise ValueError(f"stuck_gain must lie in [0, 1), got {self.stuck_gain}")
        if not (self.edge_margin >= 0 and np.isfinite(self.edge_margin)):
            raise ValueError(f"edge_margin must be finite and >= 0 [m], got {self.edge_margin}")
        if self.sampler.push_distance != self.cell.push_distance:
            raise ValueError(f"sampler.push_distance {self.sampler.push_distance} m must be the "
                             f"cell's {self.cell.push_distance} m (what the models predict)")


@dataclass(frozen=True)
class MPCResult:
    """The outcome of one MPC step.

    Attributes:
        action: (4,) float64 object-relative row of the chosen first push.
        start: (3,) float64 its push point, base frame [m]. yaw: its direction [rad].
        predicted: (H, N, 4, 4) float64 predicted poses after each push of the best sequence.
        cost: its cost (inf when every sequence breaks the workspace constraint).
        actions: (K, H, 4) float64 every sampled sequence. costs: (K,) float64 their costs
            (inf where ruled out, steps 4 and 5 of the module docstring).
        valid_steps: (K,) int64 pushes of each sequence that passed the collision check.
        num_candidates: first-push candidates before the collision check.
        num_rejected: of those, rejected by it.
        collision_s: wall time of the step's sweep collision and workspace checks [s], over
            every round of the stuck rule.
    """

    action: np.ndarray
    start: np.ndarray
    yaw: float
    predicted: np.ndarray
    cost: float
    actions: np.ndarray
    costs: np.ndarray
    valid_steps: np.ndarray
    num_candidates: int
    num_rejected: int
    collision_s: float


def _start_in_workspace(start: np.ndarray, cell: CellGeometry) -> np.ndarray:
    """(K,) bool: whether push points (K, 3) [m] lie in the workspace box, bounds included (the
    executor's safety envelope refuses any other push goal, SafetyEnvelope.push_goal_error)."""
    bounds = np.array(cell.workspace_bounds)  # (3, 2)
    return np.all((start >= bounds[:, 0]) & (start <= bounds[:, 1]), axis=1)


def slender_objects(objects: ObjectSet, ratio: float) -> np.ndarray:
    """(N,) bool: objects whose height (twice the half-extent along their most vertical body
    axis) exceeds ``ratio`` times the smallest of their two other half-extents."""
    vertical = up_axes(objects.poses)
    rows = np.arange(objects.num_objects)
    height = 2.0 * objects.sizes[rows, vertical]
    footprint = np.where(np.arange(3)[None, :] == vertical[:, None], np.inf, objects.sizes)
    return height > ratio * footprint.min(axis=1)


def _knocked(before: np.ndarray, after: np.ndarray, pushed: np.ndarray, fragile: np.ndarray,
             motion: float) -> np.ndarray:
    """(K,) bool: sequences where a ``fragile`` (N,) object other than the ``pushed`` (K,) one
    moves more than ``motion`` [m] (xy) from poses ``before`` to ``after`` (K, N, 4, 4)."""
    moved = np.linalg.norm(after[..., :2, 3] - before[..., :2, 3], axis=-1) > motion
    moved[np.arange(len(pushed)), pushed] = False
    return np.any(moved & fragile[None, :], axis=1)


def _pushable(task: Task, n: int) -> np.ndarray:
    """(N,) bool: the objects a push may aim at (never the target of interactive moving)."""
    allowed = np.ones(n, dtype=bool)
    if task.kind is TaskKind.INTERACTIVE_MOVING:
        allowed[task.target] = False
    return allowed


def _first_pushes(objects: ObjectSet, shape_class: np.ndarray, task: Task, config: MPCConfig,
                  rng: np.random.Generator, k: int, exhaustive: bool
                  ) -> tuple[np.ndarray, int, int, float]:
    """(K', 4) float64 object-relative first pushes, the candidate count, the rejections and
    the wall time of their collision and workspace checks [s]."""
    cands = push_candidates(objects.poses, objects.sizes, shape_class, objects.table_z,
                            config.sampler)
    keep = _pushable(task, objects.num_objects)[cands.object_index]
    index, start, yaw = cands.object_index[keep], cands.start[keep], cands.yaw[keep]
    scene = Scene(np.broadcast_to(objects.poses, (len(yaw), *objects.poses.shape)),
                  objects.sizes, objects.e1, objects.e2, objects.table_z)
    t0 = time.perf_counter()
    hit = push_collision(scene, shape_class, start, yaw, index, config.collision)
    hit |= ~_start_in_workspace(start, config.cell)
    collision_s = time.perf_counter() - t0
    index, start, yaw = index[~hit], start[~hit], yaw[~hit]
    if len(yaw) == 0:
        return np.zeros((0, 4)), int(keep.sum()), int(hit.sum()), collision_s
    if exhaustive and len(yaw) <= k:
        chosen = np.arange(len(yaw))
    else:
        owners = np.unique(index)
        picked = owners[rng.integers(len(owners), size=k)]
        chosen = np.empty(k, dtype=np.int64)
        for o in owners:
            rows = np.flatnonzero(picked == o)
            options = np.flatnonzero(index == o)
            chosen[rows] = options[rng.integers(len(options), size=len(rows))]
    index, start, yaw = index[chosen], start[chosen], yaw[chosen]
    direction = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    standoff = np.einsum("kd,kd->k", objects.poses[index, :2, 3] - start[:, :2], direction)
    rows = np.stack([index.astype(np.float64), yaw, start[:, 2] - objects.table_z, standoff],
                    axis=1)
    return rows, int(keep.sum()), int(hit.sum()), collision_s


def _later_pushes(poses: np.ndarray, objects: ObjectSet, shape_class: np.ndarray, task: Task,
                  sampler: PushSamplerConfig, rng: np.random.Generator) -> np.ndarray:
    """(K, 4) float64 object-relative pushes drawn on the grid against predicted ``poses``
    (K, N, 4, 4), as in step 2 of the module docstring."""
    k, n = poses.shape[:2]
    heights = sampler.tip_clearance + sampler.height_step * np.arange(sampler.num_heights)
    tops = object_tops(objects.poses, objects.sizes) - objects.table_z - sampler.top_margin
    allowed = np.flatnonzero(_pushable(task, n) & (heights[0] < tops))
    index = allowed[rng.integers(len(allowed), size=k)]
    yaw = 2 * np.pi * rng.integers(sampler.num_directions, size=k) / sampler.num_directions
    direction = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    pushed = poses[np.arange(k), index]
    support = paired_support(pushed, objects.sizes[index], shape_class[index], -direction)
    ahead = paired_support(pushed, objects.sizes[index], shape_class[index], direction)
    # Both conditions hold for a prefix of the ascending heights: draw among that prefix.
    fits = (heights[None, :] < tops[index, None]) & stable_heights(heights[None, :],
                                                                    ahead[:, None], sampler)
    num_heights = np.maximum(fits.sum(axis=1), 1)
    height = heights[np.floor(rng.random(k) * num_heights).astype(np.int64)]
    standoff = (support + sampler.finger_clearance
                + sampler.standoff_step * rng.integers(sampler.num_standoffs, size=k))
    return np.stack([index.astype(np.float64), yaw, height, standoff], axis=1)


def plan_push(model: DynamicsModel, objects: ObjectSet, shape_class: np.ndarray, task: Task,
              config: MPCConfig, rng: np.random.Generator,
              planner: GraspPlanner | None = None) -> MPCResult | None:
    """One MPC step: the best first push for ``task`` on the recognised scene.

    Args:
        model: the dynamics model (e.g. ``create_backend("sqpdnet")``).
        objects: the recognised scene, base frame.
        shape_class: (N,) ShapeClass values of the objects.
        task: the task.
        config: the MPC settings.
        rng: the source of every random draw.
        planner: the grasp planner, required for the grasping tasks.

    Returns:
        The chosen push with its predicted poses and cost, or None when no push candidate is
        collision-free.
    """
    horizon = config.horizon or task.default_horizon
    best = _plan_horizon(model, objects, shape_class, task, config, rng, planner, horizon)
    if (best is None or task.kind is not TaskKind.INTERACTIVE_MOVING
            or horizon >= config.stuck_horizon):
        return best
    scene = Scene(objects.poses[None], objects.sizes, objects.e1, objects.e2, objects.table_z)
    enough = (1.0 - config.stuck_gain) * float(
        task_cost(task, objects.poses[None, None], scene, config.cell)[0])
    collision_s = best.collision_s
    while not best.cost < enough and horizon < config.stuck_horizon:
        horizon += 1
        longer = _plan_horizon(model, objects, shape_class, task, config, rng, planner, horizon)
        if longer is None:
            break
        collision_s += longer.collision_s
        if longer.cost < best.cost:
            best = longer
    return replace(best, collision_s=collision_s)


def _plan_horizon(model: DynamicsModel, objects: ObjectSet, shape_class: np.ndarray, task: Task,
                  config: MPCConfig, rng: np.random.Generator, planner: GraspPlanner | None,
                  horizon: int) -> MPCResult | None:
    """Steps 1-5 of the module docstring with sequences of ``horizon`` pushes."""
    k = config.num_sequences
    first, num_candidates, num_rejected, collision_s = _first_pushes(
        objects, shape_class, task, config, rng, k, exhaustive=horizon == 1)
    if len(first) == 0:
        return None
    k = len(first)
    scene_shape = Scene(np.broadcast_to(objects.poses, (k, *objects.poses.shape)),
                        objects.sizes, objects.e1, objects.e2, objects.table_z)
    actions = np.empty((k, horizon, 4))
    predicted = np.empty((k, horizon, *objects.poses.shape))
    valid = np.ones(k, dtype=bool)
    valid_steps = np.zeros(k, dtype=np.int64)
    poses = scene_shape.poses.copy()
    fragile = np.zeros(objects.num_objects, dtype=bool)
    if config.slender_ratio is not None:
        fragile = slender_objects(objects, config.slender_ratio) & _pushable(
            task, objects.num_objects)
    knocked = np.zeros(k, dtype=bool)
    for step in range(horizon):
        rows = first if step == 0 else _later_pushes(poses, objects, shape_class, task,
                                                     config.sampler, rng)
        push = resolve_pushes(rows, ActionFrame.OBJECT_RELATIVE, poses, objects.table_z)
        if step > 0:
            t0 = time.perf_counter()
            scene = Scene(poses, objects.sizes, objects.e1, objects.e2, objects.table_z)
            valid &= ~push_collision(scene, shape_class, push.start, push.yaw,
                                     rows[:, 0].astype(np.int64), config.collision)
            valid &= _start_in_workspace(push.start, config.cell)
            collision_s += time.perf_counter() - t0
        nxt = model.predict(poses, objects, push)
        knocked |= valid & _knocked(poses, nxt, rows[:, 0].astype(np.int64), fragile,
                                    config.contact_motion)
        poses = np.where(valid[:, None, None, None], nxt, poses)
        valid_steps += valid
        actions[:, step] = rows
        predicted[:, step] = poses
    # A sequence cut before step t keeps its last valid state from then on.
    costs = task_cost(task, predicted, scene_shape, config.cell, planner, start=objects.poses,
                      edge_margin=config.edge_margin)
    if np.any(~knocked & np.isfinite(costs)):
        costs = np.where(knocked, np.inf, costs)
    best = int(np.argmin(costs))
    start = resolve_pushes(actions[best:best + 1, 0], ActionFrame.OBJECT_RELATIVE,
                           objects.poses[None], objects.table_z)
    return MPCResult(action=actions[best, 0].copy(), start=start.start[0],
                     yaw=float(start.yaw[0]), predicted=predicted[best], cost=float(costs[best]),
                     actions=actions, costs=costs, valid_steps=valid_steps,
                     num_candidates=num_candidates, num_rejected=num_rejected,
                     collision_s=collision_s)
