"""The push primitive of SQPD-Net (appendix D.1; as the authors' simulator executes it).

A push is ``(start, yaw, distance)``: the *push point* ``start`` (3,) in the base frame [m]
(its z is the push height, table top or above), the push direction ``yaw`` [rad] about the base
z axis, and the travel ``distance`` [m] (0.10 m in the paper). The closed gripper is pitched
``pitch`` (15 deg) off vertical, leaning into the push direction: tool orientation
``Rz(yaw) @ Ry(pi - pitch)``, i.e. the hand z axis points down and forward. The tool tip
(:data:`sim_bridge.cell.robot_config.TOOL_TIP_OFFSET` along hand z) is placed on the tool axis
through the push point, ``tip_standoff`` behind it (back up the axis), so the fingers' extension
hits the push point. The default standoff reproduces the authors' geometry (their finger frame
0.06 m above the push point): the tip is 16.5 mm above and 4.4 mm behind the push point, and
the lowest finger corner clears the push height by about 5 mm, so a push at table height does
not scrape the table. :func:`push_tool_pose` gives this pose for planners.

Phases (each sent to the robot's joint trajectory controller with :meth:`PandaRobot.set_trajectory`,
then the world is stepped until the arm has converged):

1. ``approach``: joint-space move from the current (capture) pose to ``approach_height`` above
   the start (collision-free transit).
2. ``descend``: straight vertical line down to the start, Cartesian via points every
   ``line_step``, at ``descend_speed``.
3. ``push``: ``num_via_points`` (10) equally spaced via points along the push line at
   ``push_speed`` (quasi-static).
4. ``retreat``: straight up by ``retreat_height`` at ``retreat_speed``.
5. ``return``: joint-space move back to the capture pose (collision-free transit).

With ``PushConfig.fast_transit`` the two transit phases (1 and 5) are *teleports*
(:meth:`PandaRobot.reset_joints`) instead of tracked motions: a data-generation shortcut that
assumes the transit is collision-free (the approach pose is above everything in the workspace).
The contact phases 2-4 always go through the tracker.

Rejections are reported in :class:`PushResult`, never raised: IK failure, any
object moved more than ``collision_tolerance`` during approach + descent (a collision before the
push), the tool more than ``reach_tolerance`` from the start (or the end) of the push line, any
object's height changed by more than ``height_tolerance`` (fallen or tilted), any object centre
outside the workspace box (``world.config.workspace_bounds``). Rolling the scene back after a
rejection is the *caller's* job (``state = world.save_state()`` before the push,
``world.restore_state(state)`` and ``robot.reset_controller()`` after); :func:`execute_push`
stops at the first rejection and leaves the world as it is.

Everything is stepped: durations become step counts of the world's fixed time step, never
wall-clock time, so the same state and push give the same result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim_bridge.cell.robot import PandaRobot
from sqpd_core.cell import CellGeometry
from sqpd_core.geometry.transforms import make_pose, rot_z
from sqpd_core.planning.gripper import PushToolConfig
from sqpd_core.planning.trajectory import MotionConfig

__all__ = [
    "PHASES",
    "PushConfig",
    "PushFailure",
    "PushPhase",
    "PushPlan",
    "PushReason",
    "PushResult",
    "PushWorld",
    "execute_push",
    "plan_push",
    "push_tool_pose",
]

FloatArray = NDArray[np.float64]

#: Phase names, in execution order.
PHASES: tuple[str, ...] = ("approach", "descend", "push", "retreat", "return")


class PushReason(StrEnum):
    """Outcome codes of a push (``PushResult.reason`` / ``PushFailure.reason``)."""

    OK = "ok"
    INVALID_INPUT = "invalid_input"
    IK_APPROACH = "ik_failed_approach"
    IK_DESCENT = "ik_failed_descent"
    IK_PUSH = "ik_failed_push"
    IK_RETREAT = "ik_failed_retreat"
    COLLISION_ON_DESCENT = "collision_on_descent"
    START_NOT_REACHED = "start_not_reached"
    END_NOT_REACHED = "end_not_reached"
    OBJECT_HEIGHT_CHANGED = "object_height_changed"
    OBJECT_LEFT_WORKSPACE = "object_left_workspace"
    TRACKING_TIMEOUT = "tracking_timeout"


_IK_PHASE_ORDER = (
    PushReason.IK_APPROACH,
    PushReason.IK_DESCENT,
    PushReason.IK_PUSH,
    PushReason.IK_RETREAT,
)


@dataclass(frozen=True)
class PushConfig:
    """Parameters of the push primitive. Validated on construction (``ValueError``)."""

    #: Default push travel [m] (the cell's, :attr:`CellGeometry.push_distance`).
    distance: float = CellGeometry.push_distance
    #: Via points along the push line (paper: 10), each solved by IK. This and the other
    #: via point / speed defaults below are the executor's
    #: (:class:`sqpd_core.planning.trajectory.MotionConfig`, their one owner).
    num_via_points: int = MotionConfig.num_via_points
    #: Tool tilt off vertical, leaning into the push direction [rad] (paper: 15 deg). The tool
    #: geometry's one owner is :class:`sqpd_core.planning.gripper.PushToolConfig`, which the
    #: planner's sweep check uses too.
    pitch: float = PushToolConfig.pitch
    #: Tool tip distance behind the push point along the tool axis [m]; 0.0171 = the paper's
    #: finger frame 0.06 m above the push point (0.06 / cos 15deg - (0.1034 - 0.0584)).
    tip_standoff: float = PushToolConfig.tip_standoff
    #: Height of the approach pose above the tool tip's start pose [m] (paper: 0.3; clears the
    #: 0.192 m workspace height from any push height, which ``fast_transit`` relies on).
    approach_height: float = PushToolConfig.approach_height
    #: Lift above the end of the push line after the push [m] (paper: 0.3).
    retreat_height: float = MotionConfig.retreat_height
    #: Gripper opening during the push [m] (closed).
    gripper_width: float = 0.0
    #: Tool speed along the push line [m/s] (quasi-static; paper: 0.05).
    push_speed: float = MotionConfig.push_speed
    #: Tool speed of the vertical descent [m/s].
    descend_speed: float = MotionConfig.descend_speed
    #: Tool speed of the vertical retreat [m/s].
    retreat_speed: float = MotionConfig.retreat_speed
    #: Spacing of the IK via points on the descent and retreat lines [m].
    line_step: float = MotionConfig.line_step
    #: Mean joint speed of the transit moves (largest joint) [rad/s]; the cubic peaks at 1.5x.
    transit_joint_speed: float = 0.8
    #: Shortest transit move [s] (also lets the gripper close during the approach).
    min_transit_time: float = 0.5
    #: Largest joint change between neighbouring IK via points [rad]; more = IK branch flip.
    max_joint_step: float = MotionConfig.max_joint_step
    #: Teleport the collision-free transit phases instead of tracking them (data generation).
    fast_transit: bool = False
    #: Extra time a phase may take after its reference ends before it times out [s].
    phase_timeout: float = 2.0
    #: Time the scene settles after the retreat, before the final checks [s].
    settle_time: float = 0.25
    #: Reject if any object moved more than this during approach + descent [m] (authors': 0.5 mm).
    collision_tolerance: float = 5e-4
    #: Reject if the tool is farther than this from the push start / end [m] (authors': 1 cm).
    reach_tolerance: float = 0.01
    #: Reject if the tool orientation differs by more than this (Frobenius norm) (authors': 0.05).
    orientation_tolerance: float = 0.05
    #: Reject if any object's height changed by more than this [m] (authors': 0.5 mm).
    height_tolerance: float = 5e-4

    def __post_init__(self) -> None:
        positive = {
            "distance": self.distance,
            "approach_height": self.approach_height,
            "retreat_height": self.retreat_height,
            "push_speed": self.push_speed,
            "descend_speed": self.descend_speed,
            "retreat_speed": self.retreat_speed,
            "line_step": self.line_step,
            "transit_joint_speed": self.transit_joint_speed,
            "min_transit_time": self.min_transit_time,
            "max_joint_step": self.max_joint_step,
            "phase_timeout": self.phase_timeout,
            "collision_tolerance": self.collision_tolerance,
            "reach_tolerance": self.reach_tolerance,
            "orientation_tolerance": self.orientation_tolerance,
            "height_tolerance": self.height_tolerance,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if self.num_via_points < 1:
            raise ValueError(f"num_via_points must be >= 1, got {self.num_via_points}")
        if not 0.0 <= self.pitch < math.pi / 2:
            raise ValueError(f"pitch must be in [0, pi/2) rad, got {self.pitch}")
        if not (math.isfinite(self.tip_standoff) and self.tip_standoff >= 0.0):
            raise ValueError(f"tip_standoff must be >= 0 m, got {self.tip_standoff}")
        if not (math.isfinite(self.settle_time) and self.settle_time >= 0.0):
            raise ValueError(f"settle_time must be >= 0 s, got {self.settle_time}")
        if not 0.0 <= self.gripper_width <= 0.08:
            raise ValueError(f"gripper_width must be in [0, 0.08] m, got {self.gripper_width}")


@dataclass(frozen=True)
class PushPhase:
    """One phase of a push, as sent to :meth:`PandaRobot.set_trajectory`.

    Attributes:
        name: one of :data:`PHASES`.
        times: (P,) float64 time_from_start [s], strictly increasing.
        positions: (P, 7) float64 arm joint positions [rad], controller joint order.
        velocities: (P, 7) float64 arm joint velocities [rad/s], last row zero.
        tool_positions: (P, 3) float64 tool-tip targets in the base frame [m] (FK of the
            transit end points for the transit phases).
    """

    name: str
    times: FloatArray
    positions: FloatArray
    velocities: FloatArray
    tool_positions: FloatArray

    @property
    def duration(self) -> float:
        """Length of the reference [s]."""
        return float(self.times[-1])


@dataclass(frozen=True)
class PushPlan:
    """A planned push: the five phases and the tool poses at the ends of the push line.

    Attributes:
        phases: the phases in :data:`PHASES` order.
        start_tool_pose: (4, 4) float64 tool-tip pose at the start of the push line (base frame).
        end_tool_pose: (4, 4) float64 tool-tip pose at the end of the push line (base frame).
        flipped: True if the hand is turned by pi about the tool axis (the fingers are
            symmetric; used when the nominal orientation is out of joint 7's range).
    """

    phases: tuple[PushPhase, ...]
    start_tool_pose: FloatArray
    end_tool_pose: FloatArray
    flipped: bool

    def phase(self, name: str) -> PushPhase:
        """The phase called ``name``."""
        for phase in self.phases:
            if phase.name == name:
                return phase
        raise KeyError(name)

    @property
    def duration(self) -> float:
        """Total reference time of all phases [s] (transit included)."""
        return sum(p.duration for p in self.phases)


@dataclass(frozen=True)
class PushFailure:
    """Why :func:`plan_push` found no plan: a :class:`PushReason` and a human-readable message."""

    reason: PushReason
    message: str


@dataclass(frozen=True)
class PushResult:
    """Outcome of :func:`execute_push`.

    Attributes:
        success: True if the push ran and passed every check.
        reason: :class:`PushReason` code (``"ok"`` on success).
        message: human-readable detail (empty on success).
        phase_times: sim seconds spent in each executed phase (teleported transits: 0).
        phase_steps: physics steps of each executed phase.
        steps: total physics steps of the push (settling included).
    """

    success: bool
    reason: PushReason
    message: str = ""
    phase_times: dict[str, float] = field(default_factory=dict)
    phase_steps: dict[str, int] = field(default_factory=dict)
    steps: int = 0


class _Cell(Protocol):
    @property
    def workspace_bounds(self) -> FloatArray:
        """(3, 2) float64 [min, max] of the workspace box along x, y, z, base frame [m]."""
        ...


class PushWorld(Protocol):
    """What :func:`execute_push` needs from the world (``cell.world.SimWorld`` has it)."""

    @property
    def config(self) -> _Cell:
        """The cell parameters (only ``workspace_bounds`` is used)."""
        ...

    @property
    def robot(self) -> PandaRobot:
        """The simulated Panda."""
        ...

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps, calling ``robot.apply_control`` before each."""
        ...

    def object_poses(self) -> FloatArray:
        """(N, 4, 4) float64 object poses in the base frame [m]."""
        ...


def push_tool_pose(
    point: ArrayLike, yaw: float, config: PushConfig, flipped: bool = False
) -> FloatArray:
    """Tool-tip pose that puts the tool axis through a push point.

    Args:
        point: (3,) float64 push point in the base frame [m].
        yaw: push direction about the base z axis [rad].
        config: push parameters (``pitch``, ``tip_standoff``).
        flipped: turn the hand by pi about the tool axis.

    Returns:
        (4, 4) float64 tool-tip pose in the base frame.
    """
    c, s = math.cos(math.pi - config.pitch), math.sin(math.pi - config.pitch)
    R_pitch = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    R = rot_z(yaw) @ R_pitch
    if flipped:
        R = R @ rot_z(math.pi)
    tip = np.asarray(point, dtype=np.float64) - config.tip_standoff * R[:, 2]
    return make_pose(R, tip)


def plan_push(
    robot: PandaRobot,
    start: ArrayLike,
    yaw: float,
    distance: float | None,
    config: PushConfig,
    q_seed: ArrayLike,
    return_joints: ArrayLike | None = None,
) -> PushPlan | PushFailure:
    """Solve the IK of every waypoint of a push and time the phases.

    The nominal hand orientation is tried first, then the one turned by pi about the tool
    axis; the first for which every waypoint has an IK solution (continuous along the lines)
    is used.

    Args:
        robot: the Panda (its kinematic model; the simulation is not touched).
        start: (3,) float64 push point in the base frame [m].
        yaw: push direction [rad].
        distance: push travel [m]; None = ``config.distance``.
        config: push parameters.
        q_seed: (7,) float64 arm joints [rad] the approach starts from (the capture pose).
        return_joints: (7,) float64 arm joints [rad] to return to; None = ``q_seed``.

    Returns:
        A :class:`PushPlan`, or a :class:`PushFailure` (``invalid_input`` or ``ik_failed_*``).
    """
    p0 = np.asarray(start, dtype=np.float64)
    travel = config.distance if distance is None else float(distance)
    seed = np.asarray(q_seed, dtype=np.float64)
    home = seed if return_joints is None else np.asarray(return_joints, dtype=np.float64)
    if p0.shape != (3,) or not np.all(np.isfinite(p0)):
        return PushFailure(PushReason.INVALID_INPUT, f"start must be 3 finite numbers, got {p0}")
    if not (math.isfinite(yaw) and math.isfinite(travel) and travel > 0.0):
        return PushFailure(
            PushReason.INVALID_INPUT, f"need finite yaw and distance > 0, got {yaw}, {travel}"
        )
    lower, upper = robot.joint_limits
    for name, q in (("q_seed", seed), ("return_joints", home)):
        if q.shape != (7,) or not np.all(np.isfinite(q)) or np.any((q < lower) | (q > upper)):
            return PushFailure(
                PushReason.INVALID_INPUT, f"{name} must be 7 joints within the limits, got {q}"
            )
    failures = []
    for flipped in (False, True):
        plan = _plan_with_orientation(robot, p0, yaw, travel, config, seed, home, flipped)
        if isinstance(plan, PushPlan):
            return plan
        failures.append(plan)
    return max(failures, key=lambda f: _IK_PHASE_ORDER.index(f.reason))  # the furthest phase


def _plan_with_orientation(
    robot: PandaRobot,
    p0: FloatArray,
    yaw: float,
    travel: float,
    config: PushConfig,
    seed: FloatArray,
    home: FloatArray,
    flipped: bool,
) -> PushPlan | PushFailure:
    """:func:`plan_push` for one of the two hand orientations."""
    direction = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    start_pose = push_tool_pose(p0, yaw, config, flipped)
    end_pose = push_tool_pose(p0 + travel * direction, yaw, config, flipped)
    R = start_pose[:3, :3]
    tip0, tip1 = start_pose[:3, 3], end_pose[:3, 3]
    up = np.array([0.0, 0.0, 1.0])
    above = tip0 + config.approach_height * up

    q_above = robot.solve_ik(make_pose(R, above), seed)
    if q_above is None:
        return PushFailure(
            PushReason.IK_APPROACH,
            f"no IK for the approach pose {np.round(above, 4).tolist()} (flipped={flipped})",
        )
    lines = (
        ("descend", above, tip0, config.line_step, config.descend_speed, PushReason.IK_DESCENT),
        ("push", tip0, tip1, travel / config.num_via_points, config.push_speed, PushReason.IK_PUSH),
        (
            "retreat",
            tip1,
            tip1 + config.retreat_height * up,
            config.line_step,
            config.retreat_speed,
            PushReason.IK_RETREAT,
        ),
    )
    phases = [_transit_phase("approach", seed, q_above, above, config)]
    q_prev = q_above
    for name, a, b, max_step, speed, reason in lines:
        points = _line(a, b, max_step)
        joints = [q_prev]
        for point in points:
            q = robot.solve_ik(make_pose(R, point), joints[-1])
            if q is None:
                return PushFailure(
                    reason, f"no IK for the {name} waypoint {np.round(point, 4).tolist()}"
                )
            jump = float(np.max(np.abs(q - joints[-1])))
            if jump > config.max_joint_step:
                return PushFailure(reason, f"IK jumps {jump:.3f} rad on the {name} line")
            joints.append(q)
        segment_time = float(np.linalg.norm(points[0] - a)) / speed
        phases.append(_line_phase(name, np.array(joints), points, segment_time))
        q_prev = joints[-1]
    tip_home = robot.tool_pose(home)[:3, 3]
    phases.append(_transit_phase("return", q_prev, home, tip_home, config))
    return PushPlan(
        phases=tuple(phases), start_tool_pose=start_pose, end_tool_pose=end_pose, flipped=flipped
    )


def _line(a: FloatArray, b: FloatArray, max_step: float) -> FloatArray:
    """Points (K, 3) [m] from ``a`` (excluded) to ``b`` (included), spaced <= ``max_step``."""
    count = max(1, math.ceil(float(np.linalg.norm(b - a)) / max_step - 1e-9))
    s = np.arange(1, count + 1)[:, None] / count
    return a + s * (b - a)


def _line_phase(name: str, joints: FloatArray, points: FloatArray, dt: float) -> PushPhase:
    """Evenly timed via points with central-difference joint velocities.

    Args:
        name: phase name.
        joints: (K+1, 7) float64 rad: the joints at the line's start (where the previous phase
            stopped) followed by the K via points.
        points: (K, 3) float64 tool-tip targets of the via points [m].
        dt: time between neighbouring via points [s].

    The tool starts at rest, runs through the interior via points at the line speed and stops
    at the last one (zero velocity, as the JTC requires).
    """
    count = len(points)
    times = dt * np.arange(1, count + 1, dtype=np.float64)
    velocities = np.zeros((count, 7))
    velocities[:-1] = (joints[2:] - joints[:-2]) / (2.0 * dt)
    return PushPhase(name, times, joints[1:].copy(), velocities, points)


def _transit_phase(
    name: str, q_from: FloatArray, q_to: FloatArray, tool_to: FloatArray, config: PushConfig
) -> PushPhase:
    """A rest-to-rest joint move (one point, zero velocity: cubic) timed by its largest joint."""
    duration = max(
        config.min_transit_time, float(np.max(np.abs(q_to - q_from))) / config.transit_joint_speed
    )
    return PushPhase(
        name,
        np.array([duration]),
        q_to[None].copy(),
        np.zeros((1, 7)),
        np.asarray(tool_to, dtype=np.float64)[None].copy(),
    )


def execute_push(
    world: PushWorld,
    start: ArrayLike,
    yaw: float,
    distance: float | None,
    config: PushConfig,
    capture_joints: ArrayLike,
) -> PushResult:
    """Plan and run one push in the simulated cell, with the data-generation reject checks.

    The approach starts from the robot's current arm joints; the push ends back at
    ``capture_joints``. Stops at the first rejection and leaves the world as it is: roll back
    with ``world.restore_state`` (saved before the call) and ``robot.reset_controller()``.

    Args:
        world: the simulated cell (see :class:`PushWorld`).
        start: (3,) float64 push point in the base frame [m].
        yaw: push direction [rad].
        distance: push travel [m]; None = ``config.distance``.
        config: push parameters.
        capture_joints: (7,) float64 arm joints of the camera capture pose [rad].

    Returns:
        A :class:`PushResult`; ``success`` False with the reason for every rejection.
    """
    robot = world.robot
    q_now = robot.joint_positions()[:7]
    plan = plan_push(robot, start, yaw, distance, config, q_now, capture_joints)
    if isinstance(plan, PushFailure):
        return PushResult(False, plan.reason, plan.message)
    log = _PhaseLog(dt=robot.time_step)
    poses_before = world.object_poses()
    robot.set_gripper(config.gripper_width)
    for phase in plan.phases:
        failure = _execute_phase(world, plan, phase, config, poses_before, log)
        if failure is not None:
            return log.result(failure.reason, failure.message)
    settle = round(config.settle_time / log.dt)
    world.step(settle)
    log.record("settle", settle)
    bounds = np.asarray(world.config.workspace_bounds, dtype=np.float64)
    failure = _check_final_scene(poses_before, world.object_poses(), bounds, config)
    if failure is not None:
        return log.result(failure.reason, failure.message)
    return log.result(PushReason.OK)


@dataclass
class _PhaseLog:
    """Sim time and physics steps spent in each phase of one push (``dt``: time step [s])."""

    dt: float
    times: dict[str, float] = field(default_factory=dict)
    steps: dict[str, int] = field(default_factory=dict)

    def record(self, name: str, steps: int) -> None:
        """Log ``steps`` physics steps for phase ``name``."""
        self.times[name], self.steps[name] = steps * self.dt, steps

    def result(self, reason: PushReason, message: str = "") -> PushResult:
        """The push's outcome with the phases logged so far."""
        return PushResult(
            reason == PushReason.OK,
            reason,
            message,
            dict(self.times),
            dict(self.steps),
            sum(self.steps.values()),
        )


def _execute_phase(
    world: PushWorld,
    plan: PushPlan,
    phase: PushPhase,
    config: PushConfig,
    poses_before: FloatArray,
    log: _PhaseLog,
) -> PushFailure | None:
    """Run one phase (a teleport for a fast transit) and check it; the rejection, or None.

    Args:
        world: the simulated cell.
        plan: the push being executed (its tool poses at the ends of the push line).
        phase: the phase to run.
        config: push parameters.
        poses_before: (N, 4, 4) float64 object poses before the push, base frame [m].
        log: where the phase's time and steps are recorded.
    """
    robot = world.robot
    if config.fast_transit and phase.name in ("approach", "return"):
        robot.reset_joints(phase.positions[-1], gripper_width=config.gripper_width)
        log.record(phase.name, 0)
        return None
    converged, n = _run_phase(world, robot, phase, config, log.dt)
    log.record(phase.name, n)
    if phase.name == "descend":
        moved = _max_displacement(poses_before, world.object_poses())
        if moved > config.collision_tolerance:
            return PushFailure(
                PushReason.COLLISION_ON_DESCENT,
                f"an object moved {moved * 1e3:.2f} mm before the push (collision)",
            )
    # Where the tool must be after a phase, and the rejection if it is not there.
    reach_targets = {
        "descend": (plan.start_tool_pose, PushReason.START_NOT_REACHED),
        "push": (plan.end_tool_pose, PushReason.END_NOT_REACHED),
    }
    if phase.name in reach_targets:
        target, reason = reach_targets[phase.name]
        position_error, rotation_error = _tool_error(robot.tool_pose(), target)
        if (
            not converged
            or position_error > config.reach_tolerance
            or rotation_error > config.orientation_tolerance
        ):
            return PushFailure(
                reason,
                f"tool {position_error * 1e3:.1f} mm / {rotation_error:.3f} off the "
                f"{phase.name} target (converged={converged})",
            )
    elif not converged:
        return PushFailure(
            PushReason.TRACKING_TIMEOUT,
            f"{phase.name}: arm not within tolerance {config.phase_timeout} s after the end",
        )
    return None


def _check_final_scene(
    poses_before: FloatArray, poses_after: FloatArray, bounds: FloatArray, config: PushConfig
) -> PushFailure | None:
    """The after-push rejections (an object fell or tilted, or left the workspace), or None.

    Args:
        poses_before, poses_after: (N, 4, 4) float64 object poses before / after the push,
            base frame [m].
        bounds: (3, 2) float64 [min, max] of the workspace box along x, y, z, base frame [m].
        config: push parameters (``height_tolerance``).
    """
    if not len(poses_after):
        return None
    dz = np.abs(poses_after[:, 2, 3] - poses_before[:, 2, 3])
    if np.max(dz) > config.height_tolerance:
        k = int(np.argmax(dz))
        return PushFailure(
            PushReason.OBJECT_HEIGHT_CHANGED,
            f"object {k} height changed by {dz[k] * 1e3:.2f} mm (fell or tilted)",
        )
    centres = poses_after[:, :3, 3]
    outside = np.any((centres < bounds[:, 0]) | (centres > bounds[:, 1]), axis=1)
    if np.any(outside):
        k = int(np.argmax(outside))
        return PushFailure(
            PushReason.OBJECT_LEFT_WORKSPACE,
            f"object {k} centre {np.round(centres[k], 3).tolist()} m left the workspace",
        )
    return None


def _run_phase(
    world: PushWorld, robot: PandaRobot, phase: PushPhase, config: PushConfig, dt: float
) -> tuple[bool, int]:
    """Send a phase to the tracker and step until it is done; (converged, steps taken)."""
    robot.set_trajectory(
        list(robot.config.arm_joint_names), phase.times, phase.positions, phase.velocities
    )
    n = math.ceil(phase.duration / dt - 1e-9)
    world.step(n)
    for _ in range(math.ceil(config.phase_timeout / dt)):
        if robot.trajectory_done():
            return True, n
        world.step(1)
        n += 1
    return robot.trajectory_done(), n


def _max_displacement(before: FloatArray, after: FloatArray) -> float:
    """Largest object position change [m] between two (N, 4, 4) pose sets (0 if N = 0)."""
    if len(before) == 0:
        return 0.0
    return float(np.max(np.linalg.norm(after[:, :3, 3] - before[:, :3, 3], axis=-1)))


def _tool_error(reached: FloatArray, target: FloatArray) -> tuple[float, float]:
    """(position error [m], rotation-matrix Frobenius difference) of two (4, 4) poses."""
    return (
        float(np.linalg.norm(reached[:3, 3] - target[:3, 3])),
        float(np.linalg.norm(reached[:3, :3] - target[:3, :3])),
    )
