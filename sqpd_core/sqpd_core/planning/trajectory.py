"""The push and grasp primitives as joint trajectories for the arm's joint_trajectory_controller.

A push (appendix D.1) is ``(start, yaw, distance)``: the push point ``start`` (3,) [m, base
frame], the direction ``yaw`` [rad] about base z and the travel ``distance`` [m]. Its hand
orientation and offsets are the executed primitive's (:func:`~sqpd_core.planning.gripper.
push_hand_poses`, :class:`~sqpd_core.planning.gripper.PushToolConfig`: the one owner of the tool
geometry). Its via points, each solved by damped least-squares IK seeded from the previous one:

1. ``approach``: a joint-space move from the current joints to ``approach_height`` above the
   start (one point; the transit above the workspace is assumed free, as in the sweep check);
2. ``descend``: straight down to the start, a via point every ``line_step``;
3. ``push``: ``num_via_points`` (10, the paper's) equally spaced via points along the push line;
4. ``retreat``: straight up by ``retreat_height``, a via point every ``line_step``;
5. ``return`` (optional): a joint-space move to a given home (the camera capture pose).

A grasp (appendix C.3, hand pose of :mod:`sqpd_core.planning.grasp`): ``approach`` (joint-space
move to ``approach_height`` above the grasp, on the vertical through the pre-grasp pose
``approach_distance`` back along hand z), ``descend`` (straight down to the pre-grasp pose, then
straight along hand z into the grasp), then - after the gripper closed, a separate step - ``lift``
(straight up by ``lift_height``), a second trajectory. The hand keeps the target orientation on
every line. A push tries both hand orientations that differ by pi about the tool axis (the
fingers are symmetric) and takes the nominal one unless it has no plan (as the simulator's push
primitive does). A grasp keeps the hand pose it is given: the grasp planner checked that pose,
wrist camera included, against the objects and the table (:mod:`sqpd_core.planning.grasp`; its
candidates hold both turns), and the other turn puts the camera elsewhere (taking the shorter
of the two motions let the executor's envelope refuse descents the check had passed).

Timing (joint_trajectory_controller semantics: cubic Hermite through positions and
velocities, starting from the state at activation, here assumed at rest): every phase starts
and ends at rest. A transit is one point, timed so that its rest-to-rest cubic peaks at
``velocity_scale`` of the arm's joint velocity limits (at least ``min_transit_time``). A line
phase has evenly timed via points at the phase's tool speed with central-difference joint
velocities and zero velocity at its last point; where the exact peak joint speed of that
Hermite interpolant exceeds ``velocity_scale`` of a limit, the phase is slowed down uniformly.
``time_from_start`` is strictly increasing; the final velocity is zero.

Units: m, rad, s; joint vectors in the order ``<arm_id>_joint1..7``; poses (4, 4) in the base
frame ``<arm_id>_link0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sqpd_core.kinematics.franka import NUM_JOINTS, FrankaArm, arm_model
from sqpd_core.kinematics.ik import IKConfig, solve_hand_ik_batch, solve_hand_ik_seeded
from sqpd_core.planning.gripper import GripperModel, PushToolConfig, push_hand_poses

__all__ = ["GRASP_PHASES", "PUSH_PHASES", "ArmTrajectory", "GraspMotion", "MotionConfig",
           "MotionPlanner", "PlanFailure", "hermite_position_range", "hermite_sample",
           "hermite_speed_peak"]

#: Phase labels of a push trajectory, in order.
PUSH_PHASES = ("approach", "descend", "push", "retreat", "return")
#: Phase labels of a grasp's two trajectories (reach: approach + descend; then lift).
GRASP_PHASES = ("approach", "descend", "lift")
_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class MotionConfig:
    """Via points and timing of the push and grasp primitives (validated, ``ValueError``)."""

    arm_id: str = "panda"  # the arm whose kinematics and velocity limits are used
    tool: PushToolConfig = field(default_factory=PushToolConfig)  # push tool geometry
    gripper: GripperModel = field(default_factory=GripperModel)  # tcp_offset
    ik: IKConfig = field(default_factory=IKConfig)
    num_via_points: int = 10  # via points along the push line (paper: 10)
    line_step: float = 0.02  # via point spacing on the vertical lines [m]
    retreat_height: float = 0.30  # lift above the end of the push line (paper: 0.3) [m]
    lift_height: float = 0.10  # default lift of a grasped object [m]
    push_speed: float = 0.05  # tool speed along the push line (quasi-static; paper: 0.05) [m/s]
    descend_speed: float = 0.15  # tool speed of the vertical descents [m/s]
    retreat_speed: float = 0.20  # tool speed of the vertical retreat [m/s]
    grasp_speed: float = 0.05  # tool speed into the grasp and of the lift [m/s]
    velocity_scale: float = 0.5  # peak joint speed of the plan / the arm's limit [-]
    min_transit_time: float = 0.5  # shortest joint-space move [s]
    max_joint_step: float = 0.5  # largest joint change between via points (IK branch flip) [rad]
    limit_margin: float = 0.01  # IK solutions stay this far inside the position limits [rad]
    line_iterations: int = 30  # IK iteration cap per warm-started via point
    stop_time: float = 0.3  # time a stop trajectory takes to come to rest [s]

    def __post_init__(self) -> None:
        positive = ("line_step", "retreat_height", "lift_height", "push_speed", "descend_speed",
                    "retreat_speed", "grasp_speed", "min_transit_time", "max_joint_step",
                    "stop_time")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not (math.isfinite(self.limit_margin) and 0.0 <= self.limit_margin < 0.1):
            raise ValueError(f"limit_margin must be in [0, 0.1) rad, got {self.limit_margin}")
        if not 0.0 < self.velocity_scale <= 1.0:
            raise ValueError(f"velocity_scale must be in (0, 1], got {self.velocity_scale}")
        if self.num_via_points < 1 or self.line_iterations < 1:
            raise ValueError(f"num_via_points and line_iterations must be >= 1, got "
                             f"{self.num_via_points}, {self.line_iterations}")


@dataclass(frozen=True)
class ArmTrajectory:
    """A joint trajectory as the joint_trajectory_controller gets it, plus its start state.

    Attributes:
        joint_names: the 7 arm joints, the column order of every joint array.
        start: (7,) float64 joints at time 0 [rad], at rest (knot 0; not sent).
        times: (P,) float64 time_from_start of the points [s].
        positions: (P, 7) float64 joint positions [rad].
        velocities: (P, 7) float64 joint velocities [rad/s].
        phases: P labels, the phase of the segment that ends at each point.
        tool_targets: (P, 3) float64 commanded tool-tip positions [m, base frame] (FK of the
            point for a joint-space move).
    """

    joint_names: tuple[str, ...]
    start: np.ndarray
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    phases: tuple[str, ...]
    tool_targets: np.ndarray

    def __post_init__(self) -> None:
        p = len(self.times)
        shapes = {"start": (self.start, (NUM_JOINTS,)), "times": (self.times, (p,)),
                  "positions": (self.positions, (p, NUM_JOINTS)),
                  "velocities": (self.velocities, (p, NUM_JOINTS)),
                  "tool_targets": (self.tool_targets, (p, 3))}
        for name, (array, shape) in shapes.items():
            if np.shape(array) != shape:
                raise ValueError(f"{name}: expected shape {shape}, got {np.shape(array)}")
        if len(self.phases) != p or len(self.joint_names) != NUM_JOINTS:
            raise ValueError(f"need {p} phase labels and {NUM_JOINTS} joint names, got "
                             f"{len(self.phases)} and {len(self.joint_names)}")

    @property
    def duration(self) -> float:
        """time_from_start of the last point [s] (0 for an empty trajectory)."""
        return float(self.times[-1]) if len(self.times) else 0.0

    def knots(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P+1,) times [s], (P+1, 7) positions [rad], (P+1, 7) velocities [rad/s] with the
        start (at rest, time 0) as knot 0: what the controller interpolates."""
        return (np.concatenate([[0.0], self.times]), np.vstack([self.start, self.positions]),
                np.vstack([np.zeros(NUM_JOINTS), self.velocities]))

    def locate(self, q: np.ndarray, first: int = 0) -> tuple[int, float]:
        """Where measured joints ``q`` (7,) [rad] are along the trajectory.

        The segment (from point ``first`` on; segment i ends at point i) whose joint-space
        chord is nearest ``q``; returns its index and the time on it [s] of the nearest chord
        point. Used for progress feedback: pass the last index back as ``first`` so progress
        never goes backwards.
        """
        _, k_q, _ = self.knots()
        a, b = k_q[first:-1], k_q[first + 1:]
        chord = b - a
        length2 = np.maximum(np.einsum("ij,ij->i", chord, chord), 1e-18)
        fraction = np.clip(np.einsum("ij,ij->i", q - a, chord) / length2, 0.0, 1.0)
        distance = np.linalg.norm(a + fraction[:, None] * chord - q, axis=1)
        i = int(np.argmin(distance))
        t0 = 0.0 if first + i == 0 else float(self.times[first + i - 1])
        return first + i, t0 + float(fraction[i]) * (float(self.times[first + i]) - t0)


@dataclass(frozen=True)
class GraspMotion:
    """A planned grasp: ``reach`` (approach + descend) and, after closing, ``lift``."""

    reach: ArmTrajectory
    lift: ArmTrajectory


@dataclass(frozen=True)
class PlanFailure:
    """Why no trajectory was planned: ``reason`` (a code: ``invalid_input``, ``ik_<phase>``,
    ``ik_jump_<phase>``) and a human-readable ``message``."""

    reason: str
    message: str


def _hermite_coefficients(times: np.ndarray, q: np.ndarray, v: np.ndarray
                          ) -> tuple[np.ndarray, ...]:
    """Per segment of knots ``times`` (..., P+1), ``q`` / ``v`` (..., P+1, 7): h (..., P, 1)
    and the coefficients of qd(s) = A s^2 + B s + C on s in [0, 1] (each (..., P, 7))."""
    h = np.diff(times, axis=-1)[..., None]
    qa, qb, va, vb = q[..., :-1, :], q[..., 1:, :], v[..., :-1, :], v[..., 1:, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        chord = (qb - qa) / h
    return h, qa, va, vb, -6.0 * chord + 3.0 * va + 3.0 * vb, 6.0 * chord - 4.0 * va - 2.0 * vb


def hermite_speed_peak(times: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Exact largest |joint velocity| [rad/s] on each segment of the cubic Hermite interpolant.

    Args:
        times: (..., P+1) float64 knot times [s], increasing. q: (..., P+1, 7) float64 [rad].
        v: (..., P+1, 7) float64 knot velocities [rad/s].

    Returns:
        (..., P, 7) float64; inf where a segment has no positive duration.
    """
    h, _, va, vb, A, B = _hermite_coefficients(times, q, v)
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex = np.where(np.abs(A) > 1e-12, -B / (2.0 * A), 0.0)
    inside = (vertex > 0.0) & (vertex < 1.0)
    s = np.clip(vertex, 0.0, 1.0)
    at_vertex = np.where(inside, np.abs((A * s + B) * s + va), 0.0)
    peak = np.maximum(np.maximum(np.abs(va), np.abs(vb)), at_vertex)
    return np.where(np.broadcast_to(h > 0, peak.shape), peak, np.inf)


def hermite_position_range(times: np.ndarray, q: np.ndarray, v: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Exact smallest and largest joint positions [rad] on each Hermite segment: two
    (..., P, 7) float64 arrays (arguments as in :func:`hermite_speed_peak`)."""
    h, qa, va, _, A, B = _hermite_coefficients(times, q, v)
    low = np.minimum(qa, q[..., 1:, :])
    high = np.maximum(qa, q[..., 1:, :])
    disc = B * B - 4.0 * A * va
    root = np.sqrt(np.maximum(disc, 0.0))
    for sign in (-1.0, 1.0):  # the stationary points of q(s): roots of qd(s)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(np.abs(A) > 1e-12, (-B + sign * root) / (2.0 * A),
                         np.where(np.abs(B) > 1e-12, -va / B, 0.0))
        valid = (disc >= 0.0) & (s > 0.0) & (s < 1.0) & (h > 0)
        s = np.where(valid, s, 0.0)
        value = qa + h * s * (A * s * s / 3.0 + B * s / 2.0 + va)  # q(0) + integral of qd
        low, high = np.where(valid, np.minimum(low, value), low), np.where(
            valid, np.maximum(high, value), high)
    return low, high


def hermite_sample(times: np.ndarray, q: np.ndarray, v: np.ndarray, segment: np.ndarray,
                   s: np.ndarray) -> np.ndarray:
    """Positions (M, 7) [rad] of the Hermite interpolant of knots ``times`` (P+1,), ``q``,
    ``v`` (P+1, 7) at fractions ``s`` (M,) in [0, 1] of segments ``segment`` (M,) int."""
    h = (times[segment + 1] - times[segment])[:, None]
    qa, qb, va, vb = q[segment], q[segment + 1], v[segment], v[segment + 1]
    s = s[:, None]
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * qa + (s3 - 2 * s2 + s) * h * va
            + (-2 * s3 + 3 * s2) * qb + (s3 - s2) * h * vb)


def _line(a: np.ndarray, b: np.ndarray, count: int) -> np.ndarray:
    """(K, count, 3) points from ``a`` (K, 3) (excluded) to ``b`` (K, 3) (included)."""
    s = np.arange(1, count + 1)[None, :, None] / count
    return a[:, None] + s * (b - a)[:, None]


def _steps(length: float, step: float) -> int:
    """Via points on a line of ``length`` [m] spaced at most ``step`` [m] (at least 1)."""
    return max(1, math.ceil(length / step - 1e-9))


@dataclass(frozen=True)
class _Phase:
    """One phase of a path: ``count`` points; a transit (``speed`` None) or a line whose
    neighbouring via points are ``spacing`` (K,) [m] apart, run at ``speed`` [m/s]."""

    name: str
    count: int
    spacing: np.ndarray | None = None
    speed: float | None = None


class MotionPlanner:
    """Plans push and grasp trajectories for one arm. Not thread-safe."""

    def __init__(self, config: MotionConfig) -> None:
        self.config = config
        self.arm: FrankaArm = arm_model(config.arm_id)
        self._velocity = config.velocity_scale * np.array(self.arm.limits.velocity)

    # ----------------------------------------------------------------------------- pushes
    def push(self, start: np.ndarray, yaw: float, distance: float, q_start: np.ndarray,
             home: np.ndarray | None = None) -> ArmTrajectory | PlanFailure:
        """One push (see :meth:`push_batch`)."""
        return self.push_batch(np.reshape(start, (1, 3)), np.array([yaw], dtype=np.float64),
                               np.array([distance], dtype=np.float64), q_start, home)[0]

    def push_batch(self, start: np.ndarray, yaw: np.ndarray, distance: np.ndarray,
                   q_start: np.ndarray, home: np.ndarray | None = None
                   ) -> list[ArmTrajectory | PlanFailure]:
        """K pushes planned together (vectorised IK), each from its own start joints.

        Args:
            start: (K, 3) float64 push points [m, base frame]. yaw: (K,) float64 [rad].
            distance: (K,) float64 push travel [m], > 0.
            q_start: (7,) or (K, 7) float64 joints the approach starts from, at rest [rad].
            home: (7,) float64 joints [rad] to return to, or None (end after the retreat).

        Returns:
            Per push its trajectory (phases :data:`PUSH_PHASES`) or a :class:`PlanFailure`.
        """
        start = np.asarray(start, dtype=np.float64).reshape(-1, 3)
        k = len(start)
        yaw = np.asarray(yaw, dtype=np.float64).reshape(k)
        distance = np.asarray(distance, dtype=np.float64).reshape(k)
        q0 = np.broadcast_to(np.asarray(q_start, dtype=np.float64), (k, NUM_JOINTS)).copy()
        errors = self._push_input_errors(start, yaw, distance, q0, home)
        results: list[ArmTrajectory | PlanFailure] = [PlanFailure("invalid_input", message)
                                                      for message in errors]
        rows = np.array([i for i, message in enumerate(errors) if not message], dtype=np.int64)
        cfg = self.config
        n_d = _steps(cfg.tool.approach_height, cfg.line_step)
        n_r = _steps(cfg.retreat_height, cfg.line_step)
        for flipped in (False, True):
            if not len(rows):
                break
            hand = push_hand_poses(start[rows], yaw[rows], cfg.tool, cfg.gripper)
            if flipped:
                hand[:, :3, :2] *= -1.0  # turned by pi about the tool axis (hand z)
            h0 = hand[:, :3, 3]
            h1 = h0 + distance[rows, None] * np.stack([np.cos(yaw[rows]), np.sin(yaw[rows]),
                                                       np.zeros(len(rows))], axis=1)
            above = h0 + cfg.tool.approach_height * _UP
            points = np.concatenate([above[:, None], _line(above, h0, n_d),
                                     _line(h0, h1, cfg.num_via_points),
                                     _line(h1, h1 + cfg.retreat_height * _UP, n_r)], axis=1)
            phases = [_Phase("approach", 1),
                      _Phase("descend", n_d, np.full(len(rows), cfg.tool.approach_height / n_d),
                             cfg.descend_speed),
                      _Phase("push", cfg.num_via_points, distance[rows] / cfg.num_via_points,
                             cfg.push_speed),
                      _Phase("retreat", n_r, np.full(len(rows), cfg.retreat_height / n_r),
                             cfg.retreat_speed)]
            planned = self._plan(hand[:, :3, :3], points, phases, q0[rows], home)
            for row, result in zip(rows, planned, strict=True):
                if isinstance(result, ArmTrajectory) or not flipped:
                    results[row] = result
            rows = np.array([i for i in rows if isinstance(results[i], PlanFailure)],
                            dtype=np.int64)
        return results

    def _push_input_errors(self, start: np.ndarray, yaw: np.ndarray, distance: np.ndarray,
                           q0: np.ndarray, home: np.ndarray | None) -> list[str]:
        """Per push '' or why its input cannot be planned (finite, distance > 0, joints)."""
        joints = self._joint_error(q0)
        home_error = "" if home is None else self._joint_error(np.reshape(home, (1, -1)))[0]
        errors = []
        for i in range(len(start)):
            if not (np.all(np.isfinite(start[i])) and math.isfinite(yaw[i])
                    and math.isfinite(distance[i])):
                errors.append(f"start, yaw and distance must be finite, got {start[i].tolist()}, "
                              f"{yaw[i]}, {distance[i]}")
            elif distance[i] <= 0.0:
                errors.append(f"distance must be > 0 m, got {distance[i]}")
            else:
                errors.append(joints[i] or (f"home: {home_error}" if home_error else ""))
        return errors

    def _joint_error(self, q: np.ndarray) -> list[str]:
        """Per row of (K, 7) joints '' or why they are not 7 finite joints within the limits."""
        if q.ndim != 2 or q.shape[1] != NUM_JOINTS:
            return [f"joints must be {NUM_JOINTS} numbers, got shape {q.shape}"] * len(q)
        lower, upper = np.array(self.arm.limits.lower), np.array(self.arm.limits.upper)
        ok = np.all(np.isfinite(q), axis=1) & np.all((q >= lower) & (q <= upper), axis=1)
        return ["" if good else f"joints {np.round(row, 4).tolist()} are not finite within the "
                f"{self.arm.arm_id} limits" for good, row in zip(ok, q, strict=True)]

    # ----------------------------------------------------------------------------- grasps
    def grasp(self, hand: np.ndarray, q_start: np.ndarray, approach_distance: float,
              lift_height: float) -> GraspMotion | PlanFailure:
        """A grasp at hand pose ``hand`` (4, 4) [base frame, ``<arm_id>_hand``], from joints
        ``q_start`` (7,) [rad] at rest: approach + descend (``reach``), then ``lift``.

        Args:
            approach_distance: straight approach into the grasp along hand z [m], > 0.
            lift_height: straight lift in base z after closing [m], > 0.
        """
        hand = np.asarray(hand, dtype=np.float64)
        error = self._grasp_input_error(hand, q_start, approach_distance, lift_height)
        if error:
            return PlanFailure("invalid_input", error)
        cfg = self.config
        q0 = np.asarray(q_start, dtype=np.float64).reshape(1, NUM_JOINTS)
        grasp, R = hand[:3, 3], hand[:3, :3]
        pre = grasp - approach_distance * R[:, 2]
        above = np.array([pre[0], pre[1], max(pre[2], grasp[2] + cfg.tool.approach_height)])
        lifted = grasp + lift_height * _UP
        lines = [(above, pre, cfg.descend_speed, "descend"),
                 (pre, grasp, cfg.grasp_speed, "descend"),
                 (grasp, lifted, cfg.grasp_speed, "lift")]
        points, phases = [above[None]], [_Phase("approach", 1)]
        for a, b, speed, name in lines:
            length = float(np.linalg.norm(b - a))
            if length > 1e-9:
                n = _steps(length, cfg.line_step)
                points.append(_line(a[None], b[None], n)[0])
                phases.append(_Phase(name, n, np.array([length / n]), speed))
        planned = self._plan(R[None], np.concatenate(points)[None], phases, q0, None)[0]
        if isinstance(planned, PlanFailure):
            return planned
        return _split(planned, planned.phases.index("lift"))

    def _grasp_input_error(self, hand: np.ndarray, q_start: np.ndarray,
                           approach_distance: float, lift_height: float) -> str:
        """'' or why a grasp request cannot be planned."""
        if hand.shape != (4, 4) or not np.all(np.isfinite(hand)):
            return f"hand must be a finite (4, 4) pose, got shape {hand.shape}"
        R = hand[:3, :3]
        if (not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0
                or not np.allclose(hand[3], (0.0, 0.0, 0.0, 1.0))):
            return "hand must be a rigid pose (orthonormal rotation, last row 0 0 0 1)"
        for name, value in (("approach_distance", approach_distance),
                            ("lift_height", lift_height)):
            if not (math.isfinite(value) and value > 0):
                return f"{name} must be finite and > 0 m, got {value}"
        return self._joint_error(np.asarray(q_start, dtype=np.float64).reshape(1, -1))[0]

    def stop(self, q_hold: np.ndarray) -> ArmTrajectory:
        """Hold joints ``q_hold`` (7,) [rad]: one point at ``stop_time``, zero velocity (the
        controller brings the arm there from its state at activation)."""
        q = np.asarray(q_hold, dtype=np.float64).reshape(1, NUM_JOINTS)
        return ArmTrajectory(self.arm.joint_names, q[0].copy(),
                             np.array([self.config.stop_time]), q.copy(),
                             np.zeros((1, NUM_JOINTS)), ("stop",), self._tool(q))

    # ----------------------------------------------------------------------------- shared
    def _tool(self, q: np.ndarray) -> np.ndarray:
        """(M, 3) float64 tool-tip positions [m] at (M, 7) joints."""
        return self.config.gripper.tool_tip(self.arm.hand_poses(q))

    def _plan(self, R: np.ndarray, points: np.ndarray, phases: list[_Phase], q0: np.ndarray,
              home: np.ndarray | None) -> list[ArmTrajectory | PlanFailure]:
        """IK of the via points (K, W, 3) [hand positions, m] at orientations R (K, 3, 3), the
        timing of ``phases`` (their counts sum to W), and a return to ``home``, per row."""
        labels = [p.name for p in phases for _ in range(p.count)]
        joints, failures = self._solve(R, points, q0, labels)
        tools = points + self.config.gripper.tcp_offset * R[:, None, :, 2]
        if home is not None:
            home_q = np.broadcast_to(np.asarray(home, dtype=np.float64), (len(q0), 1, 7))
            joints = np.concatenate([joints, home_q], axis=1)
            tools = np.concatenate([tools, np.broadcast_to(self._tool(home_q[0]),
                                                           (len(q0), 1, 3))], axis=1)
            phases, labels = [*phases, _Phase("return", 1)], [*labels, "return"]
        ok = np.array([f is None for f in failures], dtype=bool)
        times, velocities = self._time(q0[ok], joints[ok], phases, ok)
        results: list[ArmTrajectory | PlanFailure] = []
        j = 0
        for i, failure in enumerate(failures):
            if failure is not None:
                results.append(failure)
                continue
            results.append(ArmTrajectory(self.arm.joint_names, q0[i].copy(), times[j],
                                         joints[i].copy(), velocities[j], tuple(labels),
                                         tools[i].copy()))
            j += 1
        return results

    def _solve(self, R: np.ndarray, points: np.ndarray, q0: np.ndarray, labels: list[str]
               ) -> tuple[np.ndarray, list[PlanFailure | None]]:
        """Joints (K, W, 7) [rad] of the via points: the first from :func:`ik_seeds`, each
        next one warm-started from its predecessor; per row None or the first failure."""
        cfg = self.config
        k, w = points.shape[:2]
        targets = np.broadcast_to(np.eye(4), (k, w, 4, 4)).copy()
        targets[:, :, :3, :3] = R[:, None]
        targets[:, :, :3, 3] = points
        joints = np.zeros((k, w, NUM_JOINTS))
        first = solve_hand_ik_seeded(self.arm, targets[:, 0], cfg.ik, cfg.limit_margin)
        joints[:, 0] = first.q
        alive = first.success.copy()
        failures: list[PlanFailure | None] = [
            None if good else PlanFailure(f"ik_{labels[0]}", f"no IK solution for the {labels[0]} "
                                          f"pose at {np.round(points[i, 0], 4).tolist()} m")
            for i, good in enumerate(alive)]
        for p in range(1, w):
            rows = np.flatnonzero(alive)
            if not len(rows):
                break
            result = solve_hand_ik_batch(self.arm, targets[rows, p], joints[rows, p - 1], cfg.ik,
                                         cfg.line_iterations, cfg.limit_margin)
            joints[rows, p] = result.q
            jump = np.max(np.abs(result.q - joints[rows, p - 1]), axis=1)
            for row, good, big in zip(rows, result.success, jump, strict=True):
                if not good:
                    failures[row] = PlanFailure(f"ik_{labels[p]}", f"no IK solution for the "
                                                f"{labels[p]} via point "
                                                f"{np.round(points[row, p], 4).tolist()} m")
                elif big > cfg.max_joint_step:
                    failures[row] = PlanFailure(f"ik_jump_{labels[p]}", f"IK jumps {big:.3f} rad "
                                                f"on the {labels[p]} line (branch change)")
            alive[rows] = result.success & (jump <= cfg.max_joint_step)
        return joints, failures

    def _time(self, q0: np.ndarray, joints: np.ndarray, phases: list[_Phase], rows: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """times (K, P) [s] and velocities (K, P, 7) [rad/s] of the points ``joints``
        (K, P, 7) after ``q0`` (K, 7); ``rows`` (bool mask) selects the line spacings."""
        k, p = joints.shape[:2]
        times, velocities = np.zeros((k, p)), np.zeros((k, p, NUM_JOINTS))
        t_end, prev, index = np.zeros(k), q0, 0
        for phase in phases:
            seg = joints[:, index:index + phase.count]
            if phase.speed is None or phase.spacing is None:  # a rest-to-rest transit
                delta = np.max(np.abs(seg[:, -1] - prev) / self._velocity, axis=1)
                times[:, index] = t_end + np.maximum(self.config.min_transit_time, 1.5 * delta)
            else:
                dt = phase.spacing[rows] / phase.speed  # (K,)
                knot_q = np.concatenate([prev[:, None], seg], axis=1)
                knot_v = np.zeros_like(knot_q)
                knot_v[:, 1:-1] = (knot_q[:, 2:] - knot_q[:, :-2]) / (2.0 * dt[:, None, None])
                local = dt[:, None] * np.arange(phase.count + 1)
                peak = hermite_speed_peak(local, knot_q, knot_v) / self._velocity
                stretch = np.maximum(1.0, np.max(peak, axis=(1, 2)))
                span = slice(index, index + phase.count)
                times[:, span] = t_end[:, None] + stretch[:, None] * local[:, 1:]
                velocities[:, span] = knot_v[:, 1:] / stretch[:, None, None]
            index += phase.count
            t_end, prev = times[:, index - 1], seg[:, -1]
        return times, velocities


def _split(path: ArmTrajectory, at: int) -> GraspMotion:
    """A grasp path cut before point ``at`` (the first lift point): reach and lift, each from
    rest (every phase ends at rest)."""
    t_cut = float(path.times[at - 1])
    reach = ArmTrajectory(path.joint_names, path.start, path.times[:at], path.positions[:at],
                          path.velocities[:at], path.phases[:at], path.tool_targets[:at])
    lift = ArmTrajectory(path.joint_names, path.positions[at - 1].copy(),
                         path.times[at:] - t_cut, path.positions[at:], path.velocities[at:],
                         path.phases[at:], path.tool_targets[at:])
    return GraspMotion(reach, lift)
