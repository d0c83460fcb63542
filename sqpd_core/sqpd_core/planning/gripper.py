"""The gripper (+ wrist camera) collision model of appendix C.3 and the push sweep check of D.3.

The Franka Hand and the wrist-mounted Azure Kinect are modelled as four boxes, axis-aligned in
the hand frame ``<arm_id>_hand`` (z = approach axis, the fingers open along y; the origin is the
flange face of the hand). Dimensions [m], half-extents in parentheses:

- ``hand``: the hand body, x in ±0.032, y in ±0.103, z in [0, 0.066] (0.032, 0.103, 0.033), an
  envelope of the Franka Hand housing;
- ``finger_left`` / ``finger_right``: z in [0.0584, 0.1124] (the fingers' base to their ends),
  0.022 wide along x and 0.021 thick along y (0.011, 0.0105, 0.027); their inner faces are at
  y = ±width/2 for a finger opening ``width`` (0 closed, 0.08 fully open);
- ``camera``: an Azure Kinect (103 x 39 x 126 mm) whose optical axis is parallel to hand z,
  optical centre 0.07 m along hand +x and 0.03 m along hand z, the body behind the front face:
  x in [0.0185, 0.1215], y in ±0.0195, z in [-0.096, 0.03] (0.0515, 0.0195, 0.063).

The tool tip (TCP, the centre of the fingertip pads) is ``tcp_offset`` = 0.1034 m along hand z.

Collision test (appendix C.3, eq. 13, in both directions): a gripper pose collides with a
superquadric when a point sampled on the gripper boxes lies inside the object, its implicit
function ``f < 1`` with the half-extents grown by ``object_margin``; and, in reverse, when a
point of the object's surface lies inside a box grown by the same margin (this catches an object
small enough to sit between the gripper samples or inside a box). The table is the half-space
below ``table_z``, optionally limited to a footprint; a pose collides with it when a box corner
is less than ``table_clearance`` above it.

Push sweep (appendix D.3, "reject the actions that collide with the objects or the table"): the
push primitive moves in joint space to ``approach_height`` above the start (assumed free, above
the workspace), descends vertically to the start, and pushes along the push line. Checked are:
the whole descent against every object and the table; the table along the push (its height does
not change, so the start pose decides); and every object *other than the pushed one* along the
push until the push point reaches the pushed object's footprint. From contact on, the scene is in
motion and contacts are what the dynamics model predicts, so they are not collisions. Poses on a
sweep are checked every ``sweep_step``; the gripper boxes are thicker than that along both sweep
directions, so nothing passes between two checked poses.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from sqpd_core.cell import DEFAULT_HAND_TO_CAMERA
from sqpd_core.planning.push_sampler import paired_support
from sqpd_core.superquadrics import implicit_function, superquadric_mesh

#: Names of the gripper boxes, in the order of :meth:`GripperModel.boxes`.
BOX_NAMES = ("hand", "finger_left", "finger_right", "camera")


@dataclass(frozen=True)
class GripperModel:
    """The Franka Hand + wrist camera as boxes in the hand frame (see the module docstring)."""

    hand_half: tuple[float, float, float] = (0.032, 0.103, 0.033)  # hand body [m]
    hand_center_z: float = 0.033  # hand body centre on hand z [m]
    finger_half: tuple[float, float, float] = (0.011, 0.0105, 0.027)  # one finger [m]
    finger_base_z: float = 0.0584  # where the fingers leave the hand body, hand z [m]
    camera_half: tuple[float, float, float] = (0.0515, 0.0195, 0.063)  # camera housing [m]
    # Housing centre [m]: on the optical axis of the nominal mount (cell.DEFAULT_HAND_TO_CAMERA),
    # its body reaching back behind the flange.
    camera_center: tuple[float, float, float] = (DEFAULT_HAND_TO_CAMERA[0][3],
                                                 DEFAULT_HAND_TO_CAMERA[1][3], -0.033)
    tcp_offset: float = 0.1034  # tool tip (fingertip pad centre) on hand z [m]
    max_width: float = 0.08  # largest finger opening of the Franka Hand [m]
    point_spacing: float = 0.01  # spacing of the sampled surface points [m]

    def __post_init__(self) -> None:
        for name in ("hand_half", "finger_half", "camera_half"):
            values = getattr(self, name)
            if len(values) != 3 or not all(v > 0 and math.isfinite(v) for v in values):
                raise ValueError(f"{name} must be 3 finite half-extents > 0 [m], got {values}")
        for name in ("tcp_offset", "max_width", "point_spacing", "finger_base_z"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0 [m], got {value}")
        if len(self.camera_center) != 3 or not all(map(math.isfinite, self.camera_center)):
            raise ValueError(f"camera_center must be 3 finite numbers [m], got "
                             f"{self.camera_center}")
        if not math.isfinite(self.hand_center_z):
            raise ValueError(f"hand_center_z must be finite [m], got {self.hand_center_z}")

    def tool_tip(self, hand: np.ndarray) -> np.ndarray:
        """Tool-tip positions of hand poses: the hand origin + ``tcp_offset`` along hand z.

        Args:
            hand: (..., 4, 4) float64 hand poses [m], any frame.

        Returns:
            (..., 3) float64 tool-tip positions [m], in the frame of ``hand``.
        """
        return hand[..., :3, 3] + self.tcp_offset * hand[..., :3, 2]

    def boxes(self, width: float) -> tuple[np.ndarray, np.ndarray]:
        """The boxes of :data:`BOX_NAMES` at finger opening ``width`` [m].

        Returns:
            ``(centers, halves)``: (4, 3) float64 box centres in the hand frame [m] and (4, 3)
            float64 half-extents [m].

        Raises:
            ValueError: ``width`` outside [0, max_width].
        """
        if not 0.0 <= width <= self.max_width:
            raise ValueError(f"width must be in [0, {self.max_width}] m, got {width}")
        finger_y = width / 2 + self.finger_half[1]
        finger_z = self.finger_base_z + self.finger_half[2]
        centers = np.array([(0.0, 0.0, self.hand_center_z), (0.0, finger_y, finger_z),
                            (0.0, -finger_y, finger_z), self.camera_center])
        halves = np.array([self.hand_half, self.finger_half, self.finger_half, self.camera_half])
        return centers, halves

    def box_points(self, width: float) -> list[np.ndarray]:
        """Points on each box's surface (a grid of about ``point_spacing``), hand frame.

        Returns:
            4 arrays (P_b, 3) float64 [m], in the order of :data:`BOX_NAMES`.
        """
        return list(_gripper_surface(self, width))


@functools.lru_cache(maxsize=8)
def _gripper_surface(gripper: GripperModel, width: float) -> tuple[np.ndarray, ...]:
    """:meth:`GripperModel.box_points`, computed once per model and opening (read-only)."""
    centers, halves = gripper.boxes(width)
    points = tuple(_box_surface(c, h, gripper.point_spacing)
                   for c, h in zip(centers, halves, strict=True))
    for p in points:
        p.flags.writeable = False
    return points


def _box_surface(center: np.ndarray, half: np.ndarray, spacing: float) -> np.ndarray:
    """(P, 3) float64 grid points [m] on the six faces of an axis-aligned box (with its edges)."""
    axes = [np.linspace(-h, h, max(2, math.ceil(2 * h / spacing) + 1)) for h in half]
    faces = []
    for axis in range(3):
        u, v = (a for a in range(3) if a != axis)
        gu, gv = np.meshgrid(axes[u], axes[v], indexing="ij")
        for sign in (-1.0, 1.0):
            face = np.empty((gu.size, 3))
            face[:, axis], face[:, u], face[:, v] = sign * half[axis], gu.ravel(), gv.ravel()
            faces.append(face)
    return np.unique(np.concatenate(faces), axis=0) + center


@dataclass(frozen=True)
class PushToolConfig:
    """Geometry of the executed push primitive that the sweep check must follow.

    The defaults are those of the simulated cell's push primitive (``sim_bridge.push.PushConfig``
    pitch / tip_standoff / approach_height; a sim test keeps them equal).
    """

    pitch: float = math.radians(15.0)  # tool axis tilt off vertical, into the push [rad]
    tip_standoff: float = 0.0171  # tool tip behind the push point along the tool axis [m]
    approach_height: float = 0.30  # height of the approach pose above the start [m]

    def __post_init__(self) -> None:
        if not 0.0 <= self.pitch < math.pi / 2:
            raise ValueError(f"pitch must be in [0, pi/2) rad, got {self.pitch}")
        if not (math.isfinite(self.tip_standoff) and self.tip_standoff >= 0):
            raise ValueError(f"tip_standoff must be >= 0 [m], got {self.tip_standoff}")
        if not (math.isfinite(self.approach_height) and self.approach_height > 0):
            raise ValueError(f"approach_height must be > 0 [m], got {self.approach_height}")


@dataclass(frozen=True)
class CollisionConfig:
    """How gripper collisions are checked (appendix C.3)."""

    gripper: GripperModel = field(default_factory=GripperModel)
    tool: PushToolConfig = field(default_factory=PushToolConfig)
    sweep_step: float = 0.01  # spacing of the checked poses along a sweep [m]
    object_margin: float = 0.003  # objects and boxes grown by this [m]
    table_clearance: float = 0.002  # lowest box corner at least this above the table [m]
    #: ((x_min, x_max), (y_min, y_max)) of the table top, base frame [m]; None = unbounded.
    table_footprint: tuple[tuple[float, float], tuple[float, float]] | None = None
    object_resolution: float = 0.02  # spacing of the object surface points (reverse test) [m]

    def __post_init__(self) -> None:
        for name in ("sweep_step", "object_resolution"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0 [m], got {value}")
        for name in ("object_margin", "table_clearance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0 [m], got {value}")
        if self.table_footprint is not None:
            (x0, x1), (y0, y1) = self.table_footprint
            if not (x0 < x1 and y0 < y1):
                raise ValueError(f"table_footprint must be ((x_min, x_max), (y_min, y_max)) "
                                 f"with min < max [m], got {self.table_footprint}")
        if self.sweep_step >= 2 * min(min(self.gripper.finger_half), min(self.gripper.hand_half)):
            raise ValueError(f"sweep_step {self.sweep_step} m must be below the thinnest box "
                             f"(so nothing passes between checked poses)")


@dataclass(frozen=True)
class Scene:
    """The recognised objects a collision check runs against, one scene per sequence.

    Attributes:
        poses: (K, N, 4, 4) float64, object poses, base frame (superquadric body frames).
        sizes: (N, 3) float64, half-extents [m].
        e1, e2: (N,) float64, shape exponents.
        table_z: table top height, base frame [m].
    """

    poses: np.ndarray
    sizes: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    table_z: float

    def __post_init__(self) -> None:
        if self.poses.ndim != 4 or self.poses.shape[2:] != (4, 4):
            raise ValueError(f"poses: expected (K, N, 4, 4), got {self.poses.shape}")
        n = self.poses.shape[1]
        if self.sizes.shape != (n, 3) or self.e1.shape != (n,) or self.e2.shape != (n,):
            raise ValueError(f"sizes (N, 3), e1 and e2 (N,) must match N = {n}")


def push_hand_poses(start: np.ndarray, yaw: np.ndarray, tool: PushToolConfig,
                    gripper: GripperModel) -> np.ndarray:
    """Hand poses at the start of pushes (the executed primitive's orientation and offsets).

    The tool orientation is ``Rz(yaw) Ry(pi - pitch)`` (hand z down and forward), the tool tip
    ``tip_standoff`` behind the push point on the tool axis, the hand ``tcp_offset`` behind it.

    Args:
        start: (K, 3) float64, push points, base frame [m].
        yaw: (K,) float64, push directions [rad].

    Returns:
        (K, 4, 4) float64 hand poses, base frame.
    """
    c, s = math.cos(math.pi - tool.pitch), math.sin(math.pi - tool.pitch)
    pitch = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    cy, sy = np.cos(yaw), np.sin(yaw)
    rz = np.zeros((len(yaw), 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = cy, -sy, sy, cy, 1.0
    R = rz @ pitch
    poses = np.zeros((len(yaw), 4, 4))
    poses[:, :3, :3] = R
    poses[:, :3, 3] = start - (tool.tip_standoff + gripper.tcp_offset) * R[:, :, 2]
    poses[:, 3, 3] = 1.0
    return poses


def table_collision(hand: np.ndarray, width: float, table_z: float,
                    config: CollisionConfig) -> np.ndarray:
    """Whether gripper poses come closer than ``table_clearance`` to the table top.

    Args:
        hand: (M, 4, 4) float64 hand poses, base frame. width: finger opening [m].

    Returns:
        (M,) bool, True where a box corner over the table footprint is too low.
    """
    centers, halves = config.gripper.boxes(width)
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    corners = (centers[:, None, :] + signs[None] * halves[:, None, :]).reshape(-1, 3)  # (32, 3)
    world = corners @ np.swapaxes(hand[:, :3, :3], 1, 2) + hand[:, None, :3, 3]  # (M, 32, 3)
    low = world[..., 2] < table_z + config.table_clearance
    if config.table_footprint is not None:
        (x0, x1), (y0, y1) = config.table_footprint
        x, y = world[..., 0], world[..., 1]
        low &= (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    return np.asarray(low.any(axis=1))


def _object_points(size: np.ndarray, e1: float, e2: float, spacing: float) -> np.ndarray:
    """(V, 3) float64 points [m] on a superquadric's surface, body frame, about ``spacing``
    apart (mesh vertices, deterministic; read-only, computed once per shape)."""
    return _object_surface(tuple(float(v) for v in size), float(e1), float(e2), spacing)


@functools.lru_cache(maxsize=64)
def _object_surface(size: tuple[float, float, float], e1: float, e2: float,
                    spacing: float) -> np.ndarray:
    """The cached body of :func:`_object_points`."""
    resolution = max(2, math.ceil(2 * max(size) / spacing))
    vertices, _ = superquadric_mesh(np.array(size), e1, e2, resolution)
    vertices.flags.writeable = False
    return vertices


def _inside(points: np.ndarray, half: np.ndarray, strict: bool) -> np.ndarray:
    """Where points lie in axis-aligned boxes about the origin: |p_i| < half_i on every axis
    (``strict``) or <= half_i.

    Args:
        points: (T, 3, ...) float64, the coordinates on axis 1 [m].
        half: (3,) or (T, 3) float64 half-extents [m] (one box, or one per row).

    Returns:
        (T, ...) bool.

    Axis by axis: numpy's reduction over a length-3 last axis (``np.all(..., axis=-1)``) took
    13x as long on (400, 2500, 3) points, and these tests are most of the sweep check's time.
    """
    test = np.less if strict else np.less_equal
    extra = (None,) * (points.ndim - 2)  # half's rows against the trailing point axes
    return (test(np.abs(points[:, 0]), half[(..., 0, *extra)])
            & test(np.abs(points[:, 1]), half[(..., 1, *extra)])
            & test(np.abs(points[:, 2]), half[(..., 2, *extra)]))


def _boxes_overlap(half_a: np.ndarray, rotation: np.ndarray, centre: np.ndarray,
                   half_b: np.ndarray) -> np.ndarray:
    """Whether pairs of oriented boxes overlap, by the separating axis theorem (15 axes).

    Box A is axis-aligned at the origin of its frame; box B has its axes as the columns of
    ``rotation`` and its centre at ``centre``, both in A's frame. Touching counts as overlap,
    and near-parallel edges are treated as overlapping (the test only ever says "maybe").

    Args:
        half_a: (T, 3) or (3,) float64 half-extents of A [m].
        rotation: (T, 3, 3) float64, B's axes in A's frame.
        centre: (T, 3) float64, B's centre in A's frame [m].
        half_b: (3,) float64 half-extents of B [m].

    Returns:
        (T,) bool, False only where a separating axis exists.
    """
    a = np.broadcast_to(half_a, centre.shape)
    r_abs = np.abs(rotation) + 1e-9  # (T, i, j): |A_i . B_j|
    t = centre
    overlap = _inside(t, a + r_abs @ half_b, strict=False)  # A's face axes
    t_b = np.einsum("ti,tij->tj", t, rotation)
    overlap &= _inside(t_b, np.einsum("ti,tij->tj", a, r_abs) + half_b,
                       strict=False)  # B's face axes
    for i in range(3):  # the 9 edge-edge axes A_i x B_j
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            distance = np.abs(t[:, i2] * rotation[:, i1, j] - t[:, i1] * rotation[:, i2, j])
            radius = (a[:, i1] * r_abs[:, i2, j] + a[:, i2] * r_abs[:, i1, j]
                      + half_b[j1] * r_abs[:, i, j2] + half_b[j2] * r_abs[:, i, j1])
            overlap &= distance <= radius
    return overlap


def sweep_collision(hand_start: np.ndarray, direction: np.ndarray, length: np.ndarray,
                    width: float, scene: Scene, check: np.ndarray,
                    config: CollisionConfig) -> np.ndarray:
    """Whether a gripper translating along straight lines touches any checked object.

    The hand moves from ``hand_start`` by ``t * direction``, t in [0, length], its orientation
    fixed; poses every ``sweep_step`` (and the end) are tested as in the module docstring.
    Exact prefilters leave the point tests only for pose / box / object triples that can
    collide: per sweep, the bounding spheres of box and object against the segment the box
    centre runs along; per pose, the object's bounding sphere against the box, then the
    object's bounding box against the box (all grown by the margin); and a gripper point outside
    the object's grown bounding box is never inside it, so the implicit function is evaluated
    only on the points within. The result is the same as testing every point of every pose.

    Args:
        hand_start: (K, 4, 4) float64 hand poses at the sweep start, base frame.
        direction: (K, 3) float64 unit sweep directions, base frame.
        length: (K,) float64 sweep lengths [m], >= 0 (0 tests the start pose only).
        width: finger opening [m].
        scene: the K scenes (one per sweep).
        check: (K, N) bool, which objects each sweep is tested against.

    Returns:
        (K,) bool, True where the sweep collides with a checked object.
    """
    k_count, n_count = check.shape
    steps = int(math.ceil(float(np.max(length, initial=0.0)) / config.sweep_step)) + 1
    t = np.minimum(np.arange(steps)[None, :] * config.sweep_step, length[:, None])  # (K, S)
    positions = hand_start[:, None, :3, 3] + t[..., None] * direction[:, None, :]  # (K, S, 3)
    rotation = hand_start[:, :3, :3]
    centers, halves = config.gripper.boxes(width)
    box_points = config.gripper.box_points(width)
    margin = config.object_margin
    hit = np.zeros(k_count, dtype=bool)
    box_offset = np.einsum("kij,bj->kbi", rotation, centers)  # (K, B, 3) box centres - hand
    for n in range(n_count):
        size = scene.sizes[n]
        grown = size + margin
        body = _object_points(size, scene.e1[n], scene.e2[n], config.object_resolution)
        object_radius = float(np.linalg.norm(size)) + margin
        object_centre = scene.poses[:, n, :3, 3]  # (K, 3)
        for b in range(len(centers)):
            # Prefilter 0, per sweep: the box centre runs along a segment; the box and the
            # object are within their bounding spheres of the segment and the object centre.
            rel = object_centre - hand_start[:, :3, 3] - box_offset[:, b]
            along = np.clip(np.einsum("kd,kd->k", rel, direction), 0.0, length)
            reach = float(np.linalg.norm(halves[b])) + margin + object_radius
            off = rel - along[:, None] * direction
            rows = np.flatnonzero(check[:, n] & ~hit & (
                off[:, 0] ** 2 + off[:, 1] ** 2 + off[:, 2] ** 2 <= reach ** 2))
            if len(rows) == 0:
                continue
            # Prefilter 1, per pose: the object's bounding sphere against the grown box.
            box_center = positions[rows] + box_offset[rows, b][:, None, :]  # (K', S, 3)
            offset = (object_centre[rows, None, :] - box_center) @ rotation[rows]  # box frame
            out = np.maximum(np.abs(offset) - halves[b] - margin, 0.0)
            kk, ss = np.nonzero(out[..., 0] ** 2 + out[..., 1] ** 2 + out[..., 2] ** 2
                                <= object_radius ** 2)
            if len(kk) == 0:
                continue
            kk = rows[kk]
            obj = scene.poses[kk, n]  # (T, 4, 4)
            # Hand frame into the object's body frame: local = A p + d, A = R_o^T R_h,
            # d = R_o^T (x_h - t_o) (row vectors: p @ A^T + d).
            relative = np.swapaxes(obj[:, :3, :3], 1, 2) @ rotation[kk]  # (T, 3, 3)
            shift = np.einsum("tji,tj->ti", obj[:, :3, :3], positions[kk, ss] - obj[:, :3, 3])
            # Prefilter 2: the object's bounding box against the box, both grown.
            maybe = _boxes_overlap(grown, relative, relative @ centers[b] + shift,
                                   halves[b] + margin)
            if not maybe.any():
                continue
            kk, relative, shift = kk[maybe], relative[maybe], shift[maybe]
            # Object surface points inside the box: box frame = v A - d A - c_box, (T, 3, V);
            # one matrix product for all T poses, coordinates on axis 1.
            t_count = len(kk)
            in_box = ((np.swapaxes(relative, 1, 2).reshape(-1, 3) @ body.T).reshape(t_count, 3, -1)
                      - (np.einsum("ti,tij->tj", shift, relative) + centers[b])[:, :, None])
            contained = _inside(in_box, halves[b] + margin, strict=False).any(axis=1)
            hit[kk[contained]] = True
            # Gripper points inside the object (only those within its grown bounding box), for
            # the poses not decided yet: (T', 3, P).
            rest = np.flatnonzero(~contained)
            if len(rest) == 0:
                continue
            kk, relative, shift = kk[rest], relative[rest], shift[rest]
            local = ((relative.reshape(-1, 3) @ box_points[b].T).reshape(len(kk), 3, -1)
                     + shift[:, :, None])
            pair, point = np.nonzero(_inside(local, grown, strict=True))
            if len(pair):
                f = implicit_function(local[pair, :, point], grown, scene.e1[n], scene.e2[n])
                hit[kk[pair[f < 1.0]]] = True
    return hit


def push_collision(scene: Scene, shape_class: np.ndarray, start: np.ndarray, yaw: np.ndarray,
                   target: np.ndarray, config: CollisionConfig) -> np.ndarray:
    """Whether pushes collide on their sweep (descent, then the free travel of the push).

    Args:
        scene: K scenes, one per push.
        shape_class: (N,) ShapeClass values of the objects.
        start: (K, 3) float64 push points, base frame [m].
        yaw: (K,) float64 push directions [rad].
        target: (K,) int64, the object each push is aimed at.

    Returns:
        (K,) bool, True for a push to reject.
    """
    k_count, n_count = len(yaw), scene.poses.shape[1]
    hand = push_hand_poses(start, yaw, config.tool, config.gripper)
    down = np.tile([0.0, 0.0, -1.0], (k_count, 1))
    above = hand.copy()
    above[:, 2, 3] += config.tool.approach_height
    everything = np.ones((k_count, n_count), dtype=bool)
    hit = table_collision(hand, 0.0, scene.table_z, config)
    hit |= sweep_collision(above, down, np.full(k_count, config.tool.approach_height), 0.0,
                           scene, everything & ~hit[:, None], config)
    direction = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    rows = np.arange(k_count)
    centre = scene.poses[rows, target, :2, 3]
    # Support of the pushed object's footprint behind it (each push its own).
    support = paired_support(scene.poses[rows, target], scene.sizes[target],
                             shape_class[target], -direction)
    standoff = np.einsum("kd,kd->k", centre - start[:, :2], direction)
    free = np.maximum(standoff - support, 0.0)
    others = everything.copy()
    others[rows, target] = False
    others &= ~hit[:, None]
    heading = np.concatenate([direction, np.zeros((k_count, 1))], axis=1)
    hit |= sweep_collision(hand, heading, free, 0.0, scene, others, config)
    return hit

