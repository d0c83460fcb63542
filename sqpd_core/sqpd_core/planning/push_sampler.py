"""The push action sampler of appendix D.1 (data generation) and D.3 (MPC candidates).

For a chosen object, a push goes through the object's centre along one of 8 world-frame
directions θ = d·2π/8. Its start point is on the push line behind the object, at one of 4
standoffs, and at one of 5 heights spaced by workspace_height / 4 that lie below the object's
top. That gives at most 8 × 5 × 4 = 160 candidates per object.

Project choices (where they differ from the authors' code, it is said):
- Heights are push-point heights above the table: ``tip_clearance + i · 0.048`` m, i = 0..4
  (0 to 19.2 cm with the default clearance 0, as in the paper; the push primitive keeps the
  fingers clear of the table at height 0), kept when below the object's top minus ``top_margin``.
- Standoffs start at the object's footprint *support distance* along the push direction (exact
  for boxes and cylinders in any orientation) plus ``finger_clearance``, then step by
  ``standoff_step``: the start point never lies inside the object's footprint. The reference
  code used min(width, depth) instead, which put starts inside long boxes.
- Tipping (``tip_ratio``, off by default): the planar models predict no tipping, and a pushed
  object tips over the footprint edge ahead of it when the push is high for that edge's
  distance from the centre (the support distance along the push direction, ``b``). With a
  ratio set, a height ``h`` is kept only where ``h <= tip_ratio * b``; the lowest height
  (``tip_clearance``, 0 by default) always stays.
  Measured in the simulated cell (Panda fingers, one standing object pushed 10 cm at 4.8 cm):
  objects with ``b`` <= 2.4 cm tipped (2 and 2.4 cm thick boxes, a 4 cm thick box, cylinders of
  radius 2 and 2.4 cm), those with ``b`` >= 3 cm did not, and none tipped at height 0. The MPC
  sets it (a tipped cylinder then rolls, off the table too); data generation keeps it off and
  rejects a push that tipped an object after the fact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sqpd_core.cell import CellGeometry
from sqpd_core.data.objects import ShapeClass

#: The MPC's tip_ratio [-] (the one owner; mpc_planner uses it): in the simulated cell a 4.8 cm
#: push tipped every standing object whose footprint reached <= 2.4 cm ahead of its centre and
#: none that reached >= 3 cm, so 1.6 (4.8 / 3) allows the push only where none tipped.
#: 1.0 (a wider margin, tried first) left no 4.8 cm push on the known set's 3 cm cylinders, and
#: height-0 pushes alone, the hand low between tall neighbours, found no push that separated them.
MPC_TIP_RATIO = 1.6


@dataclass(frozen=True)
class PushSamplerConfig:
    """Discretisation of the push candidates."""

    num_directions: int = 8  # push directions, equally spaced over [0, 2π)
    num_heights: int = 5  # candidate heights
    height_step: float = 0.048  # spacing of the heights [m] (workspace height 0.192 m / 4)
    tip_clearance: float = 0.0  # lowest push-point height above the table [m]
    top_margin: float = 0.01  # heights must be this far below the object's top [m]
    num_standoffs: int = 4  # start points on the push line
    finger_clearance: float = 0.015  # gap between footprint and fingertip at the first standoff [m]
    standoff_step: float = 0.02  # spacing of the standoffs [m]
    push_distance: float = CellGeometry.push_distance  # push length [m]
    #: Heights above tip_ratio x the support distance ahead are dropped; None keeps them all [-].
    tip_ratio: float | None = None

    def __post_init__(self) -> None:
        if self.tip_ratio is not None and not (self.tip_ratio > 0 and np.isfinite(self.tip_ratio)):
            raise ValueError(f"tip_ratio must be None or finite and > 0, got {self.tip_ratio}")
        for name in ("num_directions", "num_heights", "num_standoffs"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("height_step", "standoff_step", "push_distance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0 [m], got {getattr(self, name)}")
        for name in ("tip_clearance", "top_margin", "finger_clearance"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0 [m], got {getattr(self, name)}")


@dataclass(frozen=True)
class PushCandidates:
    """M push candidates, base frame.

    Attributes:
        object_index: (M,) int64, the object each push is aimed at.
        start: (M, 3) float64, fingertip start point [m].
        yaw: (M,) float64, push direction [rad].
    """

    object_index: np.ndarray
    start: np.ndarray
    yaw: np.ndarray

    def __len__(self) -> int:
        return len(self.yaw)


def object_tops(poses: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Highest point of each object's bounding box.

    Args:
        poses: (N, 4, 4) float64, base frame. sizes: (N, 3) float64 half-extents [m].

    Returns:
        (N,) float64 heights [m], base frame.
    """
    return poses[:, 2, 3] + np.einsum("nj,nj->n", np.abs(poses[:, 2, :3]), sizes)


def footprint_support(poses: np.ndarray, sizes: np.ndarray, shape_class: np.ndarray,
                      directions: np.ndarray) -> np.ndarray:
    """Support distance of each object's footprint along planar unit directions.

    Args:
        poses: (N, 4, 4) float64, base frame. sizes: (N, 3) float64 half-extents [m].
        shape_class: (N,) ShapeClass values; cylinders have their axis along body z.
        directions: (D, 2) float64 unit vectors in the base xy plane.

    Returns:
        (N, D) float64 [m]: max over the object of (x − centre)·u.
    """
    u = np.concatenate([directions, np.zeros((len(directions), 1))], axis=1)  # (D, 3)
    along = np.einsum("nij,di->ndj", poses[:, :3, :3], u)  # u in body coordinates, (N, D, 3)
    return _support(along, sizes[:, None], np.asarray(shape_class)[:, None])


def paired_support(poses: np.ndarray, sizes: np.ndarray, shape_class: np.ndarray,
                   directions: np.ndarray) -> np.ndarray:
    """Support distance of object k's footprint along direction k alone: the diagonal of
    :func:`footprint_support` without the K x K table.

    Args:
        poses: (K, 4, 4) float64, base frame. sizes: (K, 3) float64 half-extents [m].
        shape_class: (K,) ShapeClass values. directions: (K, 2) float64 unit vectors.

    Returns:
        (K,) float64 [m].
    """
    u = np.concatenate([directions, np.zeros((len(directions), 1))], axis=1)  # (K, 3)
    along = np.einsum("kij,ki->kj", poses[:, :3, :3], u)  # (K, 3)
    return _support(along, sizes, np.asarray(shape_class))


def _support(along: np.ndarray, sizes: np.ndarray, shape_class: np.ndarray) -> np.ndarray:
    """Support [m] of boxes / upright-in-body-z cylinders of half-extents ``sizes`` (..., 3)
    along body-frame unit vectors ``along`` (..., 3); ``shape_class`` (...) broadcasts."""
    box = np.sum(np.abs(along) * sizes, axis=-1)
    radial = np.linalg.norm(along[..., :2], axis=-1)
    cylinder = sizes[..., 0] * radial + sizes[..., 2] * np.abs(along[..., 2])
    return np.where(shape_class == ShapeClass.CYLINDER, cylinder, box)


def stable_heights(heights: np.ndarray, ahead: np.ndarray, config: PushSamplerConfig
                   ) -> np.ndarray:
    """Whether pushes at ``heights`` leave the object standing (``tip_ratio``, see the module
    docstring).

    Args:
        heights: (..., H) float64 push-point heights above the table [m].
        ahead: (..., 1) or broadcastable float64 support distance of the pushed object's
            footprint along the push direction [m].

    Returns:
        (..., H) bool; all True when ``config.tip_ratio`` is None, and at the lowest height
        (``config.tip_clearance``).
    """
    if config.tip_ratio is None:
        return np.ones(np.broadcast_shapes(np.shape(heights), np.shape(ahead)), dtype=bool)
    heights = np.asarray(heights)
    return (heights <= config.tip_ratio * np.asarray(ahead)) | (heights <= config.tip_clearance)


def push_candidates(poses: np.ndarray, sizes: np.ndarray, shape_class: np.ndarray,
                    table_z: float, config: PushSamplerConfig) -> PushCandidates:
    """Every candidate push for every object (at most 160 per object with the defaults).

    Args:
        poses: (N, 4, 4) float64, object poses, base frame.
        sizes: (N, 3) float64, half-extents [m].
        shape_class: (N,) ShapeClass values.
        table_z: table top height [m], base frame.
        config: the discretisation.
    """
    yaws = 2 * np.pi * np.arange(config.num_directions) / config.num_directions
    directions = np.stack([np.cos(yaws), np.sin(yaws)], axis=1)
    support = footprint_support(poses, sizes, shape_class, -directions)  # behind the object
    ahead = footprint_support(poses, sizes, shape_class, directions)  # the edge it tips over
    heights = config.tip_clearance + config.height_step * np.arange(config.num_heights)
    tops = object_tops(poses, sizes) - table_z - config.top_margin
    standoff_steps = config.standoff_step * np.arange(config.num_standoffs)

    n, d, h, s = len(poses), len(yaws), len(heights), len(standoff_steps)
    obj, di, hi, si = np.meshgrid(np.arange(n), np.arange(d), np.arange(h), np.arange(s),
                                  indexing="ij")
    keep = (heights[hi] < tops[obj]) & stable_heights(heights[hi], ahead[obj, di], config)
    obj, di, hi, si = obj[keep], di[keep], hi[keep], si[keep]
    standoff = support[obj, di] + config.finger_clearance + standoff_steps[si]
    start = np.empty((len(obj), 3))
    start[:, :2] = poses[obj, :2, 3] - standoff[:, None] * directions[di]
    start[:, 2] = table_z + heights[hi]
    return PushCandidates(object_index=obj.astype(np.int64), start=start, yaw=yaws[di])


def sample_push(candidates: PushCandidates, rng: np.random.Generator) -> int:
    """Index of one candidate drawn as the data generator does (appendix D.1).

    The object is drawn uniformly among objects with candidates, then a candidate uniformly among
    that object's; returns -1 when there are none.
    """
    if len(candidates) == 0:
        return -1
    objects = np.unique(candidates.object_index)
    chosen = objects[rng.integers(len(objects))]
    options = np.flatnonzero(candidates.object_index == chosen)
    return int(options[rng.integers(len(options))])
