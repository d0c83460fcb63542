"""Joint trajectories of the Panda's arm controller: validation and the interpolated reference.

The semantics are franka_ros2's ``joint_trajectory_controller`` (see
:meth:`sim_bridge.cell.robot.PandaRobot.set_trajectory`):

* a trajectory names all 7 arm joints (any order, mapped by name), has strictly increasing
  ``time_from_start`` and, if velocities are given, zero velocity at the last point; anything
  else raises :class:`InvalidTrajectory` (:func:`validate_trajectory`);
* it is bound to the commanded state at activation (:meth:`ActiveTrajectory.start`), which
  becomes knot 0; the reference interpolates from there through the points: cubic Hermite when
  velocities are given, linear when only positions are (as the JTC does; discouraged);
* after the last point the reference holds it.

Units: s, rad, rad/s; joint vectors in the controller's order (``{arm_id}_joint1..7``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim_bridge.cell.robot_config import NUM_ARM_JOINTS

__all__ = ["ActiveTrajectory", "InvalidTrajectory", "ValidatedTrajectory", "validate_trajectory"]

FloatArray = NDArray[np.float64]


class InvalidTrajectory(ValueError):  # noqa: N818 - name fixed by the bridge node's contract
    """A joint trajectory the controller refuses; ``str(error)`` is the reason (for the log)."""


@dataclass(frozen=True)
class ValidatedTrajectory:
    """A validated trajectory in the controller's joint order.

    times: (P,) float64 s from the activation instant, strictly increasing, >= 0.
    positions: (P, 7) float64 rad. velocities: (P, 7) float64 rad/s or None (linear).
    """

    times: FloatArray
    positions: FloatArray
    velocities: FloatArray | None


@dataclass(frozen=True)
class ActiveTrajectory:
    """A trajectory bound to its start: knot 0 is the commanded state at activation.

    t0: sim time of activation [s]. dt: physics time step [s]. knot_times: (P+1,) s from t0.
    knot_positions: (P+1, 7) rad. knot_velocities: (P+1, 7) rad/s or None (linear).
    """

    t0: float
    dt: float
    knot_times: FloatArray
    knot_positions: FloatArray
    knot_velocities: FloatArray | None

    @classmethod
    def start(
        cls,
        trajectory: ValidatedTrajectory,
        t0: float,
        dt: float,
        start_q: FloatArray,
        start_qd: FloatArray,
    ) -> ActiveTrajectory:
        """Bind ``trajectory`` to the commanded state at activation.

        Args:
            trajectory: the validated trajectory.
            t0: sim time of activation [s].
            dt: physics time step [s].
            start_q: (7,) float64 commanded arm positions at ``t0`` [rad].
            start_qd: (7,) float64 commanded arm velocities at ``t0`` [rad/s].
        """
        knot_velocities = None
        if trajectory.velocities is not None:
            knot_velocities = np.vstack([start_qd, trajectory.velocities])
        return cls(
            t0=t0,
            dt=dt,
            knot_times=np.concatenate([[0.0], trajectory.times]),
            knot_positions=np.vstack([start_q, trajectory.positions]),
            knot_velocities=knot_velocities,
        )

    def elapsed(self, sim_time: float) -> float:
        """Time since activation [s], snapped to whole physics steps.

        Snapping makes the reference depend only on the number of steps taken, not on the
        absolute sim time (whose float rounding differs between, e.g., a push and its replay
        from a restored state), so replays are bit-identical.
        """
        return round((sim_time - self.t0) / self.dt) * self.dt

    def finished(self, sim_time: float) -> bool:
        """Whether the reference has reached its last point at ``sim_time`` [s]."""
        return self.elapsed(sim_time) >= float(self.knot_times[-1])

    def sample(self, sim_time: float) -> tuple[FloatArray, FloatArray]:
        """Reference (positions (7,) rad, velocities (7,) rad/s) at ``sim_time`` [s]."""
        tau = self.elapsed(sim_time)
        times = self.knot_times
        if tau >= times[-1]:
            return self.knot_positions[-1].copy(), np.zeros(NUM_ARM_JOINTS)
        tau = max(tau, 0.0)
        i = int(np.searchsorted(times, tau, side="right")) - 1
        h = float(times[i + 1] - times[i])  # > 0: a zero-length first segment is skipped
        s = (tau - float(times[i])) / h
        qa, qb = self.knot_positions[i], self.knot_positions[i + 1]
        if self.knot_velocities is None:
            return qa + s * (qb - qa), (qb - qa) / h
        va, vb = self.knot_velocities[i], self.knot_velocities[i + 1]
        s2, s3 = s * s, s * s * s
        q = (
            (2 * s3 - 3 * s2 + 1) * qa
            + (s3 - 2 * s2 + s) * h * va
            + (-2 * s3 + 3 * s2) * qb
            + (s3 - s2) * h * vb
        )
        qd = (
            (6 * s2 - 6 * s) / h * qa
            + (3 * s2 - 4 * s + 1) * va
            + (-6 * s2 + 6 * s) / h * qb
            + (3 * s2 - 2 * s) * vb
        )
        return q, qd


def validate_trajectory(
    joint_names: Sequence[str],
    times: ArrayLike,
    positions: ArrayLike,
    velocities: ArrayLike | None,
    expected: tuple[str, ...],
    lower: FloatArray,
    upper: FloatArray,
) -> ValidatedTrajectory:
    """Check a trajectory message and reorder it to the controller's joints.

    Args:
        joint_names: the message's joint names, in the column order of ``positions``.
        times: (P,) float64 time_from_start [s].
        positions: (P, 7) float64 joint positions [rad].
        velocities: (P, 7) float64 joint velocities [rad/s], or None.
        expected: the 7 arm joint names in the controller's order.
        lower, upper: (7,) float64 arm joint limits [rad], controller order.

    Raises:
        InvalidTrajectory: with the reason.
    """
    order = _column_order(list(joint_names), expected)
    t = np.asarray(times, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise InvalidTrajectory(f"times must be a non-empty (P,) array, got shape {t.shape}")
    q = _rows(positions, "positions")
    if q.shape != (t.size, NUM_ARM_JOINTS):
        raise InvalidTrajectory(f"positions must be ({t.size}, 7) to match times, got {q.shape}")
    if not np.all(np.isfinite(t)) or not np.all(np.isfinite(q)):
        raise InvalidTrajectory("times and positions must be finite (NaN or inf found)")
    _check_time_order(t)
    q = q[:, order]
    _check_limits(q, expected, lower, upper)
    v = None if velocities is None else _checked_velocities(velocities, t.size, order)
    return ValidatedTrajectory(times=t, positions=q, velocities=v)


def _rows(values: ArrayLike, name: str) -> FloatArray:
    """``values`` as a float64 array; points of different lengths (a ragged list, which numpy
    refuses to stack) are an :class:`InvalidTrajectory`, not a crash."""
    try:
        return np.asarray(values, dtype=np.float64)
    except ValueError:
        raise InvalidTrajectory(f"every point needs 7 {name}; the points have different "
                                "lengths") from None


def _column_order(names: list[str], expected: tuple[str, ...]) -> list[int]:
    """Column of each expected joint in the message; raises unless the names are exactly them."""
    if not names:
        raise InvalidTrajectory("empty joint_names")
    unknown = [n for n in names if n not in expected]
    if unknown:
        raise InvalidTrajectory(f"unknown joints {unknown}; expected {list(expected)}")
    if len(set(names)) != len(names):
        raise InvalidTrajectory(f"duplicate joint names in {names}")
    missing = [n for n in expected if n not in names]
    if missing:
        raise InvalidTrajectory(f"missing joints {missing}; all 7 arm joints are required")
    return [names.index(n) for n in expected]


def _check_time_order(t: FloatArray) -> None:
    """Raise unless the (P,) float64 times [s] start at >= 0 and increase strictly."""
    if t[0] < 0.0:
        raise InvalidTrajectory(f"time_from_start must be >= 0, got {t[0]}")
    if np.any(np.diff(t) <= 0.0):
        k = int(np.argmax(np.diff(t) <= 0.0))
        raise InvalidTrajectory(
            f"time_from_start not strictly increasing at point {k + 1}: {t[k]} -> {t[k + 1]}"
        )


def _check_limits(
    q: FloatArray, names: tuple[str, ...], lower: FloatArray, upper: FloatArray
) -> None:
    """Raise unless every (P, 7) float64 position [rad] is within the (7,) limits [rad]."""
    below, above = q < lower, q > upper
    if np.any(below | above):
        k, j = map(int, np.argwhere(below | above)[0])
        raise InvalidTrajectory(
            f"point {k}: {names[j]} = {q[k, j]:.4f} rad outside the limits "
            f"[{lower[j]:.4f}, {upper[j]:.4f}]"
        )


def _checked_velocities(velocities: ArrayLike, num_points: int, order: list[int]) -> FloatArray:
    """(P, 7) float64 finite velocities [rad/s], reordered by ``order``, last row zero."""
    v = _rows(velocities, "velocities")
    if v.shape != (num_points, NUM_ARM_JOINTS):
        raise InvalidTrajectory(f"velocities must be ({num_points}, 7) or empty, got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InvalidTrajectory("velocities must be finite (NaN or inf found)")
    v = v[:, order]
    if np.any(v[-1] != 0.0):
        raise InvalidTrajectory(f"velocity at the last point must be zero, got {v[-1].tolist()}")
    return v
