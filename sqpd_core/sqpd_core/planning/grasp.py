"""Grasp candidates, their collision check and kinematic feasibility (appendix C.3, eq. 14/15).

Candidates (rule-based, as in appendix C.3): the object's body axis closest to vertical is its
*up* axis, the other two are horizontal. Five approach directions: top-down (hand z = -base z)
and four side approaches, horizontal, against the faces of the two horizontal body axes. For each
approach direction the fingers close along each body axis perpendicular to the approach
whose extent (the distance between the antipodal contacts on the two opposite faces, 2 a) is at
most ``max_opening`` (7 cm; the Franka Hand opens 8 cm); ``num_offsets`` contact positions along
the remaining axis, each with the hand also turned by pi about its approach axis, give
``2 num_offsets`` = 6 grasps per direction and closing axis (appendix C.3: 6 per direction, 30
in all; here both closing axes are kept when both fit, so a small cube gets 12 top-down grasps
and at most 60 in all). Closing across a cylinder's round section keeps the one position on its
axis (2 grasps): only there are the contacts antipodal. A standing cylinder's yaw means
nothing (recognition fits any), so its top grasps close along body x and y turned by
0, 1, .., ``top_turns`` - 1 parts of a quarter turn: every 22.5 degrees with the default 4
(16 top grasps). With body x and y alone, the planner on the recognised yaw and the judge on
the true one disagreed: in the grasping_clutter run at 213744f, 4 trials ended
``done_on_perception_only`` after the executed grasp had lifted the cylinder 10 cm, and 12 of
the run's 20 dropped scenes (8 with 45 degree steps) have a top grasp at some 22.5 degree step
and none along the body axes. The tool tip sits ``grasp_depth`` inside the top face (top-down)
or the approached face (side).

A candidate is valid (eq. 15) when the open gripper (``max_width``) is collision-free on its
approach (a straight line of ``approach_distance`` along the hand z axis into the grasp) against
every recognised object, the target included (the fingers straddle it, the palm stays above it), and
the table (:mod:`sqpd_core.planning.gripper`; the target's neighbours grown by
``neighbour_margin`` more: mpc_planner, planning on recognised shapes, keeps 1 cm more room to
them than the judge on the true shapes, 0), when the tool tip lies inside the workspace box
(``cell``; the executor's safety envelope refuses any other grasp goal before planning,
:meth:`~sqpd_core.planning.safety.SafetyEnvelope.grasp_goal_error`; the hand may be above the box,
as in a top grasp of an object taller than about 13 cm), when the hand pose has an inverse
kinematics solution within the arm's joint limits (:mod:`sqpd_core.kinematics.ik`). With
``cost_wrist_rule`` it must also keep, at that solution, the wrist centre at the executor's
envelope height above the table (its rule 7): side grasps of low objects pass the gripper boxes
and IK, and the executor refuses them all (in the 20 dropped scenes of the grasping_large run at
213744f, 10 had such a grasp and no executable one; with the rule 3). Candidates are checked per
scene in order, ``check_chunk`` at a time, until the scene has the grasps asked for; for an
executable grasp (and with ``cost_wrist_rule``) a candidate whose wrist centre is too low on
every IK solution (the highest point of its circle about the joint-7 axis) is never checked.
Eq. 14's terminal cost is 0 when a scene has a valid grasp of the target and 1 otherwise. A
grasp to carry out (a task judged done, the grasp executed; ``best_grasps(...,
executable=True)``) must also have the executed motion:
:meth:`~sqpd_core.planning.trajectory.MotionPlanner.grasp` from ``start_joints`` (the
executor's home, where the arm rests between pushes), IK at every via point of approach,
descent and lift, and both trajectories inside the executor's safety envelope
(:class:`~sqpd_core.planning.safety.SafetyEnvelope`): what the push executor plans and checks
before it moves. Checking the grasp pose and the first via point only let grasps through whose
descent had no IK (the executor then refused them).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from enum import StrEnum
from functools import cached_property

import numpy as np

from sqpd_core.cell import DEFAULT_CAPTURE_JOINTS, CellGeometry
from sqpd_core.data.objects import ShapeClass, shape_class_from_exponents
from sqpd_core.geometry import pose_to_pos_quat, received_pose
from sqpd_core.kinematics.franka import ARM_IDS, NUM_JOINTS, FrankaArm, arm_model
from sqpd_core.kinematics.ik import IKConfig, solve_hand_ik_seeded
from sqpd_core.planning.gripper import CollisionConfig, Scene, sweep_collision, table_collision
from sqpd_core.planning.safety import SafetyConfig, SafetyEnvelope
from sqpd_core.planning.trajectory import MotionConfig, MotionPlanner, PlanFailure

#: IK of the grasp checks: a seed that stalls for 30 iterations is given up
#: (:mod:`sqpd_core.kinematics.ik`). Most candidates that fail IK are out of reach and used to
#: run all 3 x 150 iterations. Replayed on the terminal-cost calls recorded from ``sqpd bench
#: --plan`` (grasping_large, 4 scenes: 2999 predicted scenes; grasping_clutter, 3: 2794) with
#: the one-pose solver the checks used then, every scene's verdict stayed the same and
#: grasping_large's checks took 7.6 s instead of 18.6 s (clutter 2.3 s either way: there most
#: candidates collide before IK). Batched (:meth:`GraspPlanner.best_grasps`), 4 more of the
#: 2999 scenes are graspable, none less, and clutter's verdicts are the same (README, planning
#: time per MPC step).
GRASP_IK = IKConfig(stall_iterations=30, stall_gain=0.01)


class GraspKind(StrEnum):
    """Approach of a grasp."""

    TOP = "top"
    SIDE = "side"


@dataclass(frozen=True)
class GraspConfig:
    """Grasp candidates, their checks and the arm they are for."""

    max_opening: float = 0.07  # largest distance between the antipodal contacts [m]
    num_offsets: int = 3  # contact positions along the grasped face per approach direction
    offset_fraction: float = 0.5  # the positions span +- this fraction of that half-extent [-]
    grasp_depth: float = 0.02  # tool tip inside the top / approached face [m]
    approach_distance: float = 0.10  # straight approach into the grasp, along hand z [m]
    kinds: tuple[GraspKind, ...] = (GraspKind.TOP, GraspKind.SIDE)  # approaches generated
    #: Top grasps of a standing cylinder close along its body x and y turned by 0, 1, ..,
    #: top_turns - 1 times a quarter turn / top_turns about its axis [-] (1 = body x, y only).
    top_turns: int = 4
    #: Candidates per scene checked per round (GraspPlanner: a scene stops once it has its
    #: grasps; 8 took 4.6-6.0 s, 16 6.8-7.6 s on 8 x 500 predicted clutter scenes) [-].
    check_chunk: int = 8
    #: Whether a grasp that is not to be executed (the MPC's terminal cost) must also keep the
    #: executor's wrist rule at its IK solution (see the module docstring) [-].
    cost_wrist_rule: bool = False
    arm_id: str = "panda"  # the arm whose IK and joint limits decide feasibility
    ik: IKConfig = GRASP_IK  # the hand pose's IK (frozen, shared)
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    #: Extra growth of the target's neighbours (not the target, whose faces the fingers must
    #: reach) on top of ``collision.object_margin`` [m]: a planner on recognised shapes keeps
    #: this much more room to them than the check on true shapes needs.
    neighbour_margin: float = 0.0
    cell: CellGeometry = field(default_factory=CellGeometry)  # the box tool tips stay in
    #: Joints an executed grasp starts from [rad]: the executor's home_joints.
    start_joints: tuple[float, ...] = DEFAULT_CAPTURE_JOINTS

    def __post_init__(self) -> None:
        for name in ("max_opening", "grasp_depth", "approach_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0 [m], got {value}")
        if not (math.isfinite(self.neighbour_margin) and self.neighbour_margin >= 0):
            raise ValueError(f"neighbour_margin must be finite and >= 0 [m], "
                             f"got {self.neighbour_margin}")
        gripper = self.collision.gripper
        if self.max_opening + 2 * self.collision.object_margin >= gripper.max_width:
            raise ValueError(f"max_opening {self.max_opening} m + 2 object_margin must stay "
                             f"below the gripper's opening {gripper.max_width} m")
        if self.check_chunk < 1:
            raise ValueError(f"check_chunk must be >= 1, got {self.check_chunk}")
        if self.top_turns < 1:
            raise ValueError(f"top_turns must be >= 1, got {self.top_turns}")
        if self.num_offsets < 1:
            raise ValueError(f"num_offsets must be >= 1, got {self.num_offsets}")
        if not 0.0 <= self.offset_fraction < 1.0:
            raise ValueError(f"offset_fraction must be in [0, 1), got {self.offset_fraction}")
        if not self.kinds or not all(isinstance(k, GraspKind) for k in self.kinds):
            raise ValueError(f"kinds must be a non-empty tuple of GraspKind, got {self.kinds}")
        if self.arm_id not in ARM_IDS:
            raise ValueError(f"arm_id {self.arm_id!r} unknown; one of {', '.join(ARM_IDS)}")
        if (len(self.start_joints) != NUM_JOINTS
                or not all(map(math.isfinite, self.start_joints))):
            raise ValueError(f"start_joints must be {NUM_JOINTS} finite angles [rad], "
                             f"got {self.start_joints}")

    @cached_property
    def neighbour_collision(self) -> CollisionConfig:
        """The collision check of the target's neighbours: ``collision`` with its object margin
        grown by ``neighbour_margin``."""
        return replace(self.collision,
                       object_margin=self.collision.object_margin + self.neighbour_margin)


@dataclass(frozen=True)
class GraspCandidates:
    """C grasps of one object, base frame, in one scene or (leading axis K) in each of K scenes.

    Attributes:
        hand: (C, 4, 4) or (K, C, 4, 4) float64 hand poses (``<arm_id>_hand``) at the grasp.
        tcp: (C, 3) or (K, C, 3) float64 tool-tip positions [m].
        opening: (C,) float64 distance between the antipodal contacts [m].
        kind: (C,) object array of GraspKind.
    """

    hand: np.ndarray
    tcp: np.ndarray
    opening: np.ndarray
    kind: np.ndarray

    def __len__(self) -> int:
        return len(self.opening)


def _hand_poses(approach: np.ndarray, closing: np.ndarray, tcp: np.ndarray,
                tcp_offset: float) -> np.ndarray:
    """(..., 4, 4) float64 hand poses with z = ``approach``, y = ``closing`` (..., 3) (unit,
    orthogonal), tool tip at ``tcp`` (..., 3) [m]."""
    poses = np.broadcast_to(np.eye(4), (*tcp.shape[:-1], 4, 4)).copy()
    poses[..., :3, 0] = np.cross(closing, approach)
    poses[..., :3, 1] = closing
    poses[..., :3, 2] = approach
    poses[..., :3, 3] = tcp - tcp_offset * approach
    return poses


def up_axes(poses: np.ndarray) -> np.ndarray:
    """(K,) int64: each pose's body axis closest to vertical (its *up* axis), poses (K, 4, 4)."""
    return np.argmax(np.abs(poses[:, 2, :3]), axis=1)


def grasp_candidates(pose: np.ndarray, size: np.ndarray, shape: ShapeClass,
                     config: GraspConfig) -> GraspCandidates:
    """The rule-based candidates of the module docstring for one object in one scene.

    Args:
        pose: (4, 4) float64 object pose, base frame (superquadric body frame).
        size: (3,) float64 half-extents [m].
        shape: its class; a cylinder's round section (body x, y) is closed on through its axis.

    Returns:
        Up to 60 candidates (none when the object is wider than ``max_opening`` every way).
    """
    batch = scene_grasp_candidates(pose[None], size, shape, config)
    return GraspCandidates(batch.hand[0], batch.tcp[0], batch.opening, batch.kind)


def scene_grasp_candidates(poses: np.ndarray, size: np.ndarray, shape: ShapeClass,
                           config: GraspConfig) -> GraspCandidates:
    """:func:`grasp_candidates` of one object in each of K scenes at once.

    Which candidates an object has (approaches, closing axes, offsets) depends on its size,
    shape and up axis only, so K poses with the same up axis share them, in the same order.

    Args:
        poses: (K, 4, 4) float64 object poses, base frame, all with the same up axis
            (:func:`up_axes`).

    Returns:
        Hands and tool tips (K, C, ...), openings and kinds (C,).
    """
    ups = up_axes(poses)
    if len(ups) == 0 or np.any(ups != ups[0]):
        raise ValueError(f"poses must be K >= 1 poses with one up axis, got up axes {ups}")
    k_count = len(poses)
    R, centre = poses[:, :3, :3], poses[:, :3, 3]
    up = int(ups[0])
    flat = [a for a in range(3) if a != up]
    axes = {a: R[:, :, a] for a in range(3)}  # (K, 3) each
    for a in flat:  # the horizontal body axes, projected onto the table plane
        v = axes[a].copy()
        v[:, 2] = 0.0
        axes[a] = v / np.linalg.norm(v, axis=1, keepdims=True)
    axes[up] = np.tile([0.0, 0.0, 1.0], (k_count, 1))
    top = centre[:, 2] + size[up]
    tcp_offset = config.collision.gripper.tcp_offset
    offsets = np.linspace(-1.0, 1.0, config.num_offsets) * config.offset_fraction
    if config.num_offsets == 1:
        offsets = np.zeros(1)
    approaches, closings, tcps, openings, kinds = [], [], [], [], []

    def add(approach: np.ndarray, across: list[int], base: np.ndarray, kind: GraspKind,
            frame: dict[int, np.ndarray] = axes) -> None:
        """Grasps closing along each body axis of ``across`` narrow enough for the hand
        (``approach`` and ``base``: (K, 3); ``frame``: the body axes, (K, 3) each)."""
        for closing in (a for a in across if 2 * size[a] <= config.max_opening):
            (slide,) = [a for a in across if a != closing]
            # Across a round section the contacts are antipodal only on the axis: off it the
            # fingers meet the side obliquely and squeeze the object out (in the simulated cell
            # a 1.5 cm offset pushed a 6 cm cylinder 2.3 cm aside and closed on nothing).
            round_section = shape == ShapeClass.CYLINDER and {closing, slide} == {0, 1}
            for offset in (0.0,) if round_section else offsets:
                tcp = base + offset * size[slide] * frame[slide]
                for turn in (1.0, -1.0):  # the hand turned by pi about its approach axis
                    approaches.append(approach)
                    closings.append(turn * frame[closing])
                    tcps.append(tcp)
                    openings.append(2 * size[closing])
                    kinds.append(kind)

    if GraspKind.TOP in config.kinds:
        depth = min(config.grasp_depth, size[up])
        down = np.tile([0.0, 0.0, -1.0], (k_count, 1))
        base = np.column_stack([centre[:, :2], top - depth])
        # A standing cylinder's yaw is arbitrary (recognition fits any): its body x and y are
        # two of the closing directions, each antipodal, turned by the top_turns fractions of
        # a quarter turn.
        standing_cylinder = shape == ShapeClass.CYLINDER and up == 2
        for j in range(config.top_turns if standing_cylinder else 1):
            angle = j * (math.pi / 2) / config.top_turns
            c, s = math.cos(angle), math.sin(angle)
            turned = {0: c * axes[0] + s * axes[1], 1: c * axes[1] - s * axes[0], 2: axes[2]}
            add(down, flat, base, GraspKind.TOP, turned)
    if GraspKind.SIDE in config.kinds:
        for a in flat:
            (other,) = [b for b in flat if b != a]
            for sign in (1.0, -1.0):
                normal = sign * axes[a]
                depth = min(config.grasp_depth, size[a])
                add(-normal, [other, up], centre + (size[a] - depth) * normal, GraspKind.SIDE)
    if not tcps:
        return GraspCandidates(np.zeros((k_count, 0, 4, 4)), np.zeros((k_count, 0, 3)),
                               np.zeros(0), np.zeros(0, dtype=object))
    tcp = np.stack(tcps, axis=1)  # (K, C, 3)
    hands = _hand_poses(np.stack(approaches, axis=1), np.stack(closings, axis=1), tcp,
                        tcp_offset)
    return GraspCandidates(hands, tcp, np.array(openings), np.array(kinds, dtype=object))


def grasp_collision(scene: Scene, hand: np.ndarray, target: int,
                    config: GraspConfig) -> np.ndarray:
    """Whether grasps of ``target`` collide on their approach, open gripper, against every object
    (its neighbours grown by ``neighbour_margin`` more) and the table, or put the tool tip
    outside the workspace box.

    Args:
        scene: K scenes, one per grasp.
        hand: (K, 4, 4) float64 hand poses at the grasp, base frame.
        target: index of the grasped object in the scenes.

    Returns:
        (K,) bool, True for a grasp to reject.
    """
    width = config.collision.gripper.max_width
    k_count = len(hand)
    hit = table_collision(hand, width, scene.table_z, config.collision)
    hit |= ~_in_box(config.collision.gripper.tool_tip(hand), config.cell)
    approach = hand[:, :3, 2]
    every = np.ones(scene.poses.shape[:2], dtype=bool)
    checks: list[tuple[np.ndarray, CollisionConfig]] = [(every, config.collision)]
    if config.neighbour_margin > 0:
        is_target = np.zeros_like(every)
        is_target[:, target] = True
        checks = [(is_target, config.collision), (~is_target, config.neighbour_collision)]
    start = hand.copy()
    start[:, :3, 3] -= config.approach_distance * approach
    # The grasp pose alone first (cheap, rejects most in clutter), then the approach line.
    for pose, length in ((hand, 0.0), (start, config.approach_distance)):
        for check, collision in checks:
            hit |= sweep_collision(pose, approach, np.full(k_count, length), width, scene,
                                   check & ~hit[:, None], collision)
    return hit


def _in_box(position: np.ndarray, cell: CellGeometry) -> np.ndarray:
    """(K,) bool: whether positions (K, 3) [m] lie inside the workspace box (bounds included)."""
    bounds = np.array(cell.workspace_bounds)  # (3, 2)
    return np.all((position >= bounds[:, 0]) & (position <= bounds[:, 1]), axis=1)


@dataclass(frozen=True)
class GraspChoice:
    """A valid grasp (eq. 15) of one scene.

    Attributes:
        hand: (4, 4) float64 hand pose at the grasp, base frame.
        q: (7,) float64 joints [rad] reaching it, within the arm's limits.
        opening: distance between the antipodal contacts [m].
        kind: the approach.
    """

    hand: np.ndarray
    q: np.ndarray
    opening: float
    kind: GraspKind


class GraspPlanner:
    """Grasp feasibility of a target in many scenes (eq. 14), for one arm.

    Not thread-safe (owns the pinocchio model).

    Attributes:
        elapsed_s: wall time spent in :meth:`best_grasps` and :meth:`valid_grasps` so far [s].
    """

    def __init__(self, config: GraspConfig) -> None:
        self.config = config
        self.arm: FrankaArm = arm_model(config.arm_id)
        self.elapsed_s = 0.0
        self._motion = MotionPlanner(MotionConfig(arm_id=config.arm_id))
        self._envelope = SafetyEnvelope(SafetyConfig(arm_id=config.arm_id, cell=config.cell))
        # The wrist centre (link6 origin) circles the joint-7 axis (link7 z) at a fixed radius,
        # and link7 sits at a fixed pose in the hand frame: both from the model at any joints.
        q = np.array(config.start_joints)
        link7 = self.arm.frame_pose(f"{config.arm_id}_link7", q)
        wrist = self.arm.frame_pose(f"{config.arm_id}_link6", q)[:3, 3] - link7[:3, 3]
        self._wrist_radius = float(np.linalg.norm(wrist - (wrist @ link7[:3, 2]) * link7[:3, 2]))
        self._hand_to_link7 = np.linalg.solve(self.arm.hand_pose(q), link7)

    def best_grasps(self, scene: Scene, target: int,
                    executable: bool = False) -> list[GraspChoice | None]:
        """The first valid grasp of ``target`` in each of the K scenes (None where none is).

        Candidates are generated for the target's predicted pose in every scene at once
        (:func:`scene_grasp_candidates`, per up axis) and collision-checked in one batch; IK
        then runs on every collision-free one in one batch
        (:func:`~sqpd_core.kinematics.ik.solve_hand_ik_seeded`), and a scene's first reachable
        candidate, in candidate order, is its grasp. With ``executable`` the executed motion
        must also plan and pass the safety envelope (see the module docstring): for the grasp
        that is carried out, not for the cost of predicted scenes (one motion plan per
        collision-free candidate).
        """
        return [c[0] if c else None for c in self._valid(scene, target, executable, 1)]

    def valid_grasps(self, scene: Scene, target: int, executable: bool = False,
                     limit: int = 3) -> list[GraspChoice]:
        """Up to ``limit`` valid grasps of ``target`` in a single scene (K = 1), in candidate
        order (a hand pose and its twin turned by pi about the approach axis are two: the wrist
        camera sits elsewhere, and the arm may reach one and not the other). What
        :meth:`best_grasps` returns first comes first."""
        if scene.poses.shape[0] != 1:
            raise ValueError(f"valid_grasps takes one scene, got {scene.poses.shape[0]}")
        if limit < 1:
            raise ValueError(f"limit must be >= 1, got {limit}")
        return self._valid(scene, target, executable, limit)[0]

    def _valid(self, scene: Scene, target: int, executable: bool,
               limit: int) -> list[list[GraspChoice]]:
        """Per scene, up to ``limit`` valid grasps, timed."""
        t0 = time.perf_counter()
        try:
            return self._valid_grasps(scene, target, executable, limit)
        finally:
            self.elapsed_s += time.perf_counter() - t0

    def highest_wrist(self, hands: np.ndarray) -> np.ndarray:
        """(M,) float64: the highest the wrist centre (link6 origin) can be [m, base frame z]
        on any joints that reach hand poses ``hands`` (M, 4, 4): the top of its circle about
        the joint-7 axis, which the hand pose fixes."""
        link7 = hands @ self._hand_to_link7
        across = np.sqrt(np.maximum(1.0 - link7[:, 2, 2] ** 2, 0.0))  # |axis x base z|
        return link7[:, 2, 3] + self._wrist_radius * across

    def wrist_may_clear(self, hands: np.ndarray) -> np.ndarray:
        """(M,) bool: whether any joints reaching ``hands`` (M, 4, 4) can keep the wrist
        centre high enough (:meth:`_wrist_clear`); False for most side grasps of low objects."""
        return (self.highest_wrist(hands) - self.config.cell.table_z
                >= self._envelope.config.min_wrist_height)

    def _wrist_clear(self, q: np.ndarray) -> bool:
        """Whether the wrist centre at joints ``q`` (7,) [rad] keeps the safety envelope's
        height above the table (its rule 7, :mod:`~sqpd_core.planning.safety`): the check of
        a grasp that is not to be executed. An executable one is judged on its whole motion
        instead (the executor's IK may reach the pose with the wrist higher than ``q``)."""
        wrist = self.arm.frame_pose(f"{self.config.arm_id}_link6", q)[2, 3]
        return bool(wrist - self.config.cell.table_z >= self._envelope.config.min_wrist_height)

    def _executable(self, hand: np.ndarray) -> bool:
        """Whether the executor's grasp motion at ``hand`` plans from ``start_joints`` and
        passes its safety envelope (``hand`` as the executor receives it in the goal message:
        :func:`~sqpd_core.geometry.received_pose`)."""
        motion = self._motion.grasp(received_pose(*pose_to_pos_quat(hand)),
                                    np.array(self.config.start_joints),
                                    self.config.approach_distance,
                                    self._motion.config.lift_height)
        return (not isinstance(motion, PlanFailure) and self._envelope.check(motion.reach) is None
                and self._envelope.check(motion.lift) is None)

    def _valid_grasps(self, scene: Scene, target: int, executable: bool,
                      limit: int) -> list[list[GraspChoice]]:
        """The body of :meth:`_valid`."""
        k_count = scene.poses.shape[0]
        shape = ShapeClass(int(shape_class_from_exponents(scene.e1[target], scene.e2[target])))
        per_scene: list[GraspCandidates] = [GraspCandidates(*(np.zeros(0),) * 4)] * k_count
        ups = up_axes(scene.poses[:, target])
        for up in np.unique(ups):  # scenes whose target shares an up axis share candidates
            rows = np.flatnonzero(ups == up)
            batch = scene_grasp_candidates(scene.poses[rows, target], scene.sizes[target], shape,
                                           self.config)
            for i, k in enumerate(rows):
                per_scene[k] = GraspCandidates(batch.hand[i], batch.tcp[i], batch.opening,
                                               batch.kind)
        counts = np.array([len(c) for c in per_scene])
        choices: list[list[GraspChoice]] = [[] for _ in range(k_count)]
        if counts.sum() == 0:
            return choices
        owner = np.repeat(np.arange(k_count), counts)
        hands = np.concatenate([c.hand for c in per_scene if len(c)])
        first = np.concatenate([[0], np.cumsum(counts)])
        candidate = np.arange(len(owner)) - first[owner]  # index within its scene's candidates
        # Rounds over the candidates in order, ``check_chunk`` of each scene still short of
        # ``limit`` choices per round: a scene whose first candidates give its choices skips
        # the collision checks and IK of the rest (the choices are the same as checking all).
        chunk = max(self.config.check_chunk, limit)
        # The wrist rule: exact for an executable grasp (its envelope applies it), the cost's
        # check only with ``cost_wrist_rule``.
        wrist_may_clear = (self.wrist_may_clear(hands) if executable or self.config.cost_wrist_rule
                           else np.ones(len(hands), dtype=bool))
        for begin in range(0, int(counts.max()), chunk):
            short = np.array([len(c) < limit for c in choices])
            if not short.any():
                break
            rows = np.flatnonzero(short[owner] & (candidate >= begin)
                                  & (candidate < begin + chunk) & wrist_may_clear)
            if len(rows) == 0:
                continue
            checked = Scene(scene.poses[owner[rows]], scene.sizes, scene.e1, scene.e2,
                            scene.table_z)
            free = rows[~grasp_collision(checked, hands[rows], target, self.config)]
            if len(free) == 0:
                continue
            ik = solve_hand_ik_seeded(self.arm, hands[free], self.config.ik)
            for row, ok, q in zip(free, ik.success, ik.q, strict=True):  # in candidate order
                k, c = owner[row], candidate[row]
                if (ok and len(choices[k]) < limit
                        and (self._executable(hands[row]) if executable
                             else not self.config.cost_wrist_rule or self._wrist_clear(q))):
                    choices[k].append(GraspChoice(hands[row], q,
                                                  float(per_scene[k].opening[c]),
                                                  GraspKind(per_scene[k].kind[c])))
        return choices

    def terminal_cost(self, scene: Scene, target: int, executable: bool = False) -> np.ndarray:
        """Eq. 14 for each of the K scenes: (K,) float64, 0 with a valid grasp, else 1
        (``executable``: see :meth:`best_grasps`)."""
        return np.array([0.0 if g is not None else 1.0
                         for g in self.best_grasps(scene, target, executable)])
