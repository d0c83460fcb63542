"""The safety envelope every arm trajectory passes before it is sent, whoever asked for it.

:meth:`SafetyEnvelope.check` takes an :class:`~sqpd_core.planning.trajectory.ArmTrajectory`
(with the start state it is interpolated from) and returns None or the reason it is refused.
The trajectory is judged as the joint_trajectory_controller runs it: the cubic Hermite
interpolant through its knots (start at rest, then every point with its velocity). Rules:

1. ``structure``: the arm's 7 joint names in order, finite arrays, at least one point;
2. ``timing``: time_from_start > 0 and strictly increasing, zero velocity at the last point;
3. ``joint limits``: the exact range of every joint on every segment (the cubic's extrema)
   within the arm's position limits (:data:`~sqpd_core.kinematics.franka.FRANKA_LIMITS`);
4. ``velocity``: the exact peak |joint velocity| on every segment at most
   ``velocity_fraction`` of the arm's limit;
5. ``workspace box``: every corner of the gripper boxes (hand, both fingers fully open, wrist
   camera; :class:`~sqpd_core.planning.gripper.GripperModel`) inside the box over the
   workspace (:class:`~sqpd_core.cell.CellGeometry`) grown by the margins, up to ``ceiling``;
6. ``table``: the lowest gripper corner at least ``min_height`` above the table top;
7. ``wrist``: the wrist centre (``<arm_id>_link6`` origin, where joints 5-7's axes meet the
   forearm) at least ``min_wrist_height`` above the table top, at every knot and at
   ``wrist_samples`` interior instants of every segment (sampled, not certified like 5 and 6;
   the margin is the rule's). The gripper rules do not see the forearm and wrist: a side grasp
   of a low object puts them on the table. In the simulated cell (a kinematic sweep of the
   executed grasps of 12 random scenes, the robot's collision hulls against the table) the
   wrist links touched the table with the wrist centre 0.095-0.115 m above it, and not at
   0.116 m and above; pushes and top grasps keep it above 0.2 m.

Rules 5 and 6 hold on the whole continuous path, not only at samples: between two instants a
corner moves at most ``sum_j R_j |qd_j| dt``, with ``R_j`` a bound on the distance of any corner
from joint j's axis (the lengths of the kinematic chain after it plus the corner's distance
from the hand origin) and ``|qd_j|`` the segment's exact peak speed. An interval is accepted
when the smaller margin at its two ends exceeds half of that bound; otherwise it is split in
four, down to a bound of ``guard``, where a path still that close to a wall is refused.

The goal checks (:meth:`SafetyEnvelope.push_goal_error`, :meth:`grasp_goal_error`) refuse
requests before any planning: non-finite numbers, a push start or a grasp's tool tip outside the
workspace box, a push distance outside (0, ``max_push_distance``].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sqpd_core.cell import CellGeometry
from sqpd_core.geometry import received_pose
from sqpd_core.kinematics.franka import ARM_IDS, NUM_JOINTS, arm_model
from sqpd_core.planning.gripper import GripperModel
from sqpd_core.planning.trajectory import (
    ArmTrajectory,
    hermite_position_range,
    hermite_sample,
    hermite_speed_peak,
)

__all__ = ["SafetyConfig", "SafetyEnvelope"]

#: Names of the six walls of the envelope, in the column order of the margins.
_WALLS = ("x min (behind)", "x max (front)", "y min (right)", "y max (left)", "table clearance",
          "ceiling")


@dataclass(frozen=True)
class SafetyConfig:
    """Where the gripper may go and how fast the joints may turn (validated, ``ValueError``)."""

    arm_id: str = "panda"  # whose joint position and velocity limits apply
    cell: CellGeometry = field(default_factory=CellGeometry)  # workspace box and table height
    gripper: GripperModel = field(default_factory=GripperModel)  # the boxes whose corners count
    margin_back: float = 0.35  # box reach behind the workspace, -x (the capture pose) [m]
    margin_front: float = 0.10  # box reach in front of the workspace, +x [m]
    margin_side: float = 0.15  # box reach beside the workspace, +-y [m]
    ceiling: float = 0.95  # box top above the table top [m]
    min_height: float = 0.002  # lowest gripper corner above the table top [m]
    min_wrist_height: float = 0.13  # lowest wrist centre above the table top (rule 7) [m]
    wrist_samples: int = 8  # interior instants per segment where rule 7 is checked
    velocity_fraction: float = 0.8  # largest |joint velocity| / the arm's limit [-]
    max_push_distance: float = CellGeometry.push_distance  # longest accepted push [m]
    coarse_spacing: float = 0.05  # corner travel bound of the first path intervals [m]
    guard: float = 5e-4  # finest corner travel bound; closer to a wall is refused [m]

    def __post_init__(self) -> None:
        if self.arm_id not in ARM_IDS:
            raise ValueError(f"arm_id {self.arm_id!r} unknown; one of {', '.join(ARM_IDS)}")
        if self.wrist_samples < 0:
            raise ValueError(f"wrist_samples must be >= 0, got {self.wrist_samples}")
        for name in ("margin_back", "margin_front", "margin_side", "min_height",
                     "min_wrist_height"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0 [m], got {value}")
        for name in ("ceiling", "max_push_distance", "coarse_spacing", "guard"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if self.ceiling <= self.min_height:
            raise ValueError(f"ceiling {self.ceiling} m must be above min_height "
                             f"{self.min_height} m")
        if not 0.0 < self.velocity_fraction <= 1.0:
            raise ValueError(f"velocity_fraction must be in (0, 1], got {self.velocity_fraction}")
        if self.guard >= self.coarse_spacing:
            raise ValueError(f"guard {self.guard} m must be below coarse_spacing "
                             f"{self.coarse_spacing} m")

    @property
    def box(self) -> np.ndarray:
        """(3, 2) float64 [min, max] of the envelope along x, y, z [m, base frame]; z min is
        the table clearance."""
        (x0, x1), (y0, y1), _ = self.cell.workspace_bounds
        z = self.cell.table_z
        return np.array([[x0 - self.margin_back, x1 + self.margin_front],
                         [y0 - self.margin_side, y1 + self.margin_side],
                         [z + self.min_height, z + self.ceiling]])


def _gripper_corners(gripper: GripperModel) -> np.ndarray:
    """(32, 3) float64 corners of the gripper boxes (fingers fully open), hand frame [m]."""
    centers, halves = gripper.boxes(gripper.max_width)
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    return (centers[:, None, :] + signs[None] * halves[:, None, :]).reshape(-1, 3)


class SafetyEnvelope:
    """The rules of the module docstring for one arm and cell. Not thread-safe."""

    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.arm = arm_model(config.arm_id)
        self._lower = np.array(self.arm.limits.lower)
        self._upper = np.array(self.arm.limits.upper)
        self._speed = config.velocity_fraction * np.array(self.arm.limits.velocity)
        self._corners = _gripper_corners(config.gripper)
        self._box = config.box
        # R_j: joint j's placement and everything after it, plus the farthest corner [m].
        links = [float(np.linalg.norm(self.arm.model.jointPlacements[i].translation))
                 for i in range(1, NUM_JOINTS + 1)]
        hand = float(np.linalg.norm(self.arm.hand_poses(np.zeros((1, NUM_JOINTS)))[0, :3, 3]
                                    - self.arm.frame_pose(f"{self.arm.arm_id}_link7",
                                                          np.zeros(NUM_JOINTS))[:3, 3]))
        reach = float(np.max(np.linalg.norm(self._corners, axis=1))) + hand
        self._lever = np.array([sum(links[j:]) + reach for j in range(NUM_JOINTS)])

    def check(self, trajectory: ArmTrajectory) -> str | None:
        """None if ``trajectory`` passes every rule, else the first broken rule and where."""
        for rule in (self._structure, self._timing, self._joint_limits, self._velocity,
                     self._path, self._wrist):
            reason = rule(trajectory)
            if reason is not None:
                return reason
        return None

    def margins(self, q: np.ndarray) -> np.ndarray:
        """(M, 6) float64 distances [m] of the worst gripper corner from each wall of the
        envelope (:data:`_WALLS` order; negative = outside) at joints ``q`` (M, 7)."""
        hand = self.arm.hand_poses(q)
        m = len(hand)
        corners = (hand[:, :3, :3].reshape(-1, 3) @ self._corners.T).reshape(m, 3, -1)
        corners += hand[:, :3, 3, None]  # (M, 3, 32): axis, corner
        low = corners.min(axis=2) - self._box[:, 0]
        high = self._box[:, 1] - corners.max(axis=2)
        return np.stack([low[:, 0], high[:, 0], low[:, 1], high[:, 1], low[:, 2], high[:, 2]],
                        axis=1)

    def _structure(self, trajectory: ArmTrajectory) -> str | None:
        if tuple(trajectory.joint_names) != self.arm.joint_names:
            return (f"structure: joint names {list(trajectory.joint_names)} are not "
                    f"{list(self.arm.joint_names)}")
        if not len(trajectory.times):
            return "structure: no points"
        arrays = (trajectory.start, trajectory.times, trajectory.positions, trajectory.velocities)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            return "structure: non-finite start, times, positions or velocities"
        return None

    def _timing(self, trajectory: ArmTrajectory) -> str | None:
        times = trajectory.times
        if times[0] <= 0.0:
            return f"timing: the first time_from_start must be > 0 s, got {times[0]}"
        steps = np.diff(times)
        if np.any(steps <= 0.0):
            k = int(np.argmax(steps <= 0.0))
            return f"timing: time_from_start not increasing at point {k + 1} ({times[k]} -> " \
                   f"{times[k + 1]} s)"
        if np.any(trajectory.velocities[-1] != 0.0):
            return f"timing: nonzero final velocity {trajectory.velocities[-1].tolist()}"
        return None

    def _joint_limits(self, trajectory: ArmTrajectory) -> str | None:
        low, high = hermite_position_range(*trajectory.knots())
        bad = (low < self._lower) | (high > self._upper)
        if not np.any(bad):
            return None
        segment, joint = map(int, np.argwhere(bad)[0])
        return (f"joint limits: {self.arm.joint_names[joint]} reaches [{low[segment, joint]:.4f},"
                f" {high[segment, joint]:.4f}] rad on segment {segment} "
                f"({trajectory.phases[segment]}), limits [{self._lower[joint]:.4f}, "
                f"{self._upper[joint]:.4f}]")

    def _velocity(self, trajectory: ArmTrajectory) -> str | None:
        peak = hermite_speed_peak(*trajectory.knots())
        bad = peak > self._speed
        if not np.any(bad):
            return None
        segment, joint = map(int, np.argwhere(bad)[0])
        return (f"velocity: {self.arm.joint_names[joint]} reaches {peak[segment, joint]:.3f} "
                f"rad/s on segment {segment} ({trajectory.phases[segment]}), allowed "
                f"{self._speed[joint]:.3f} rad/s ({self.config.velocity_fraction:g} of the limit)")

    def _wrist(self, trajectory: ArmTrajectory) -> str | None:
        """Rule 7 at the knots and ``wrist_samples`` interior instants of each segment."""
        times, q, v = trajectory.knots()
        per = self.config.wrist_samples + 1
        segment = np.repeat(np.arange(len(times) - 1), per)
        s = np.tile(np.arange(per) / per, len(times) - 1)
        samples = np.vstack([hermite_sample(times, q, v, segment, s), q[-1:]])
        frame = f"{self.arm.arm_id}_link6"
        heights = np.array([self.arm.frame_pose(frame, row)[2, 3] for row in samples])
        heights -= self.config.cell.table_z
        worst = int(np.argmin(heights))
        if heights[worst] >= self.config.min_wrist_height:
            return None
        where = min(int(segment[worst]) if worst < len(segment) else len(times) - 2,
                    len(trajectory.phases) - 1)
        return (f"wrist: the wrist centre comes {heights[worst]:.3f} m above the table on "
                f"segment {where} ({trajectory.phases[where]}), at least "
                f"{self.config.min_wrist_height:g} m allowed")

    def _path(self, trajectory: ArmTrajectory) -> str | None:
        """Rules 5 and 6 on the continuous path (the certification of the module docstring)."""
        times, q, v = trajectory.knots()
        h = np.diff(times)
        travel = (hermite_speed_peak(times, q, v) @ self._lever) * h  # (P,) corner travel bound
        count = np.maximum(1, np.ceil(travel / self.config.coarse_spacing)).astype(np.int64)
        segment = np.repeat(np.arange(len(h)), count)
        s0 = (np.arange(len(segment)) - np.repeat(np.cumsum(count) - count, count)) / count[
            segment]
        s1 = s0 + 1.0 / count[segment]
        while True:  # each round quarters the open intervals' bound, so it ends near guard
            ends = hermite_sample(times, q, v, np.concatenate([segment, segment]),
                                  np.concatenate([s0, s1]))
            margins = self.margins(ends)
            worst = margins.min(axis=1).reshape(2, -1).min(axis=0)  # (N,) per interval
            bound = travel[segment] * (s1 - s0) / 2.0
            if np.any(margins < 0.0):
                return self._wall_reason(trajectory, margins, segment, s0, s1, "leaves")
            open_ = worst < bound
            if not np.any(open_):
                return None
            if np.any(open_ & (bound <= self.config.guard)):
                return self._wall_reason(trajectory, margins - self.config.guard, segment, s0,
                                         s1, f"comes within {self.config.guard * 1e3:g} mm of")
            segment, a, b = segment[open_], s0[open_], s1[open_]
            width = (b - a)[:, None] * np.arange(5)[None] / 4.0
            cuts = a[:, None] + width
            segment = np.repeat(segment, 4)
            s0, s1 = cuts[:, :-1].ravel(), cuts[:, 1:].ravel()

    def _wall_reason(self, trajectory: ArmTrajectory, margins: np.ndarray, segment: np.ndarray,
                     s0: np.ndarray, s1: np.ndarray, verb: str) -> str:
        """The refusal for the earliest sample with a negative entry of ``margins`` (2N, 6)
        (interval starts, then ends)."""
        fraction = np.concatenate([s0, s1])
        seg = np.concatenate([segment, segment])
        row = np.flatnonzero(margins.min(axis=1) < 0.0)
        first = row[np.lexsort((fraction[row], seg[row]))[0]]
        wall = int(np.argmin(margins[first]))
        k = int(seg[first])
        rule = "table" if wall == 4 else "workspace box"
        return (f"{rule}: the gripper {verb} the {_WALLS[wall]} wall on segment {k} "
                f"({trajectory.phases[k]}, at {fraction[first]:.3f} of it)")

    # ------------------------------------------------------------------------ goal checks
    def _outside_workspace(self, position: np.ndarray) -> str:
        """'' or why a (3,) position [m] lies outside the workspace box."""
        bounds = self.config.cell.workspace_bounds
        for axis, (low, high) in zip("xyz", bounds, strict=True):
            value = float(position["xyz".index(axis)])
            if not low <= value <= high:
                return (f"{axis} = {value:.4f} m outside the workspace [{low:.4f}, {high:.4f}] "
                        f"m")
        return ""

    def push_goal_error(self, start: np.ndarray, yaw: float, distance: float) -> str:
        """'' or why a push request is refused before planning: non-finite numbers, a start
        (3,) [m] outside the workspace box, a distance [m] outside (0, max_push_distance]."""
        start = np.asarray(start, dtype=np.float64)
        if start.shape != (3,) or not (np.all(np.isfinite(start)) and math.isfinite(yaw)
                                       and math.isfinite(distance)):
            return (f"start, yaw and distance must be finite, got {np.ravel(start).tolist()}, "
                    f"{yaw}, {distance}")
        if not 0.0 < distance <= self.config.max_push_distance:
            return (f"distance must be in (0, {self.config.max_push_distance}] m, got "
                    f"{distance}")
        outside = self._outside_workspace(start)
        return f"push start {outside}" if outside else ""

    def grasp_goal_error(self, position: np.ndarray, quaternion: np.ndarray, width: float,
                         force: float, approach_distance: float, lift_height: float) -> str:
        """'' or why a grasp request is refused before planning: non-finite numbers, a
        quaternion (x, y, z, w) off unit norm by more than 1e-3, a tool tip (the hand
        position (3,) [m] + ``tcp_offset`` along hand z: the point grasped) outside the
        workspace box, a width [m] outside (0, max_width], force <= 0 [N], negative approach
        or lift [m] (0 selects the default). The hand itself may be above the box (a top
        grasp of a tall object); rule 5 bounds the whole motion."""
        values = np.concatenate([np.ravel(position), np.ravel(quaternion),
                                 [width, force, approach_distance, lift_height]])
        if values.shape != (11,) or not np.all(np.isfinite(values)):
            return f"pose, width, force, approach and lift must be finite, got {values.tolist()}"
        with np.errstate(over="ignore"):  # a huge finite quaternion: norm inf, refused
            norm = float(np.linalg.norm(quaternion))
        if abs(norm - 1.0) > 1e-3:
            return f"orientation must be a unit quaternion, norm {norm:.6f}"
        max_width = self.config.gripper.max_width
        if not 0.0 < width <= max_width:
            return f"width must be in (0, {max_width}] m, got {width}"
        if force <= 0.0:
            return f"force must be > 0 N (a grasp), got {force}"
        if approach_distance < 0.0 or lift_height < 0.0:
            return (f"approach_distance and lift_height must be >= 0 m, got "
                    f"{approach_distance}, {lift_height}")
        hand = received_pose(np.asarray(position, dtype=np.float64), quaternion)
        outside = self._outside_workspace(self.config.gripper.tool_tip(hand))
        return f"tool tip {outside}" if outside else ""
