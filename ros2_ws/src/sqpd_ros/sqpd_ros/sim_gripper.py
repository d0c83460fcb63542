"""franka_gripper's ``~/move`` and ``~/grasp`` on the simulated fingers: speed ramp and outcome.

The sim bridge steps one :class:`GripperMotion` per gripper goal on its physics timer: before
every physics step :meth:`GripperMotion.command` gives the opening to command (a ramp from the
measured start width at ``speed``, since the simulated finger motors only take a target
position), after every tick :meth:`GripperMotion.update` sees the measured opening and decides
whether the goal is over. Pure Python (no rclpy), all times are simulation time [s].

* move (``force == 0``, franka_gripper ``~/move``): the command ramps to ``width``. Succeeds
  when the ramp is done and the fingers are within ``tolerance`` of ``width``; aborts when the
  fingers are blocked (they stopped while more than ``tolerance`` from the command) and then
  hold where they stopped.
* grasp (``force > 0``, ``~/grasp`` with epsilon inner = outer = ``tolerance``): the command
  ramps towards the finger limit on the side of ``width`` (closed, or fully open) until the
  fingers stop, on an object or at the limit. Succeeds when they stopped within ``tolerance``
  of ``width`` (and keeps squeezing); else aborts ("nothing grasped") and holds.
* Both abort at the deadline: the ramp's duration plus :data:`SETTLE_S`.

The grip force is the simulated finger motors' (RobotConfig.gripper_force), not the goal's
``force``, which selects grasp over move: a grasp holds with the finger pads' friction
(RobotConfig.finger_pad_lateral_friction) until the next move.
"""

from __future__ import annotations

import math
from collections import deque
from enum import Enum

#: Time the fingers get after the ramp before a goal is aborted [s].
SETTLE_S = 1.0
#: The fingers count as stopped when over this much time [s] ...
STALL_WINDOW_S = 0.1
#: ... they moved less than this fraction of what the ramp moves in that time.
STALL_FRACTION = 0.25
#: Width tolerance of a goal whose ``tolerance`` is 0 [m] (the action's documented default).
DEFAULT_TOLERANCE = 0.005


class Outcome(Enum):
    """How a gripper goal ended (the action's terminal state)."""

    SUCCEEDED = "succeeded"
    ABORTED = "aborted"
    CANCELED = "canceled"


def goal_error(width: float, speed: float, force: float, tolerance: float, max_width: float,
               max_speed: float) -> str:
    """Why a gripper goal is refused, or '' if it is valid (units as in MoveGripper.action)."""
    values = {"width": width, "speed": speed, "force": force, "tolerance": tolerance}
    bad = [name for name, value in values.items() if not math.isfinite(value)]
    if bad:
        return f"{', '.join(bad)} must be finite, got {values}"
    if not 0.0 <= width <= max_width:
        return f"width must be in [0, {max_width}] m, got {width}"
    if not 0.0 < speed <= max_speed:
        return f"speed must be in (0, {max_speed}] m/s, got {speed}"
    if force < 0.0 or tolerance < 0.0:
        return f"force and tolerance must be >= 0, got {force} N, {tolerance} m"
    return ""


class GripperMotion:
    """One move or grasp goal, from its start until :attr:`outcome` is set.

    Args:
        width: goal opening [m].
        speed: opening rate of the ramp [m/s], > 0.
        tolerance: success band around ``width`` [m]; 0 = :data:`DEFAULT_TOLERANCE`.
        grasp: True for a grasp (force > 0), False for a move.
        start_width: measured opening at the start [m].
        start_time: sim time at the start [s].
        max_width: the fully open opening [m].
    """

    def __init__(self, width: float, speed: float, tolerance: float, grasp: bool,
                 start_width: float, start_time: float, max_width: float) -> None:
        self.width = width
        self.speed = speed
        self.tolerance = tolerance or DEFAULT_TOLERANCE
        self.grasp = grasp
        self._max_width = max_width
        self.commanded = min(max(start_width, 0.0), max_width)
        if grasp:
            self._end = 0.0 if width <= start_width else max_width
        else:
            self._end = width
        self.deadline = start_time + abs(self._end - start_width) / speed + SETTLE_S
        self._history: deque[tuple[float, float]] = deque([(start_time, start_width)])
        self.outcome: Outcome | None = None
        self.message = ""
        self.final_width = start_width

    def command(self, dt: float) -> float:
        """Advance the ramp by ``dt`` seconds; the opening to command for the next step [m]."""
        if self.outcome is None:
            step = self.speed * dt
            self.commanded += max(-step, min(step, self._end - self.commanded))
        return self.commanded

    def update(self, time: float, measured: float) -> None:
        """Judge the goal at sim ``time`` with the ``measured`` opening; may set the outcome."""
        self._history.append((time, measured))
        while len(self._history) > 2 and self._history[1][0] <= time - STALL_WINDOW_S:
            self._history.popleft()
        reached = abs(measured - self.width) <= self.tolerance
        if self.grasp:
            if self._stopped(time):
                if reached:
                    self._finish(Outcome.SUCCEEDED, measured, "")
                else:
                    self._finish(Outcome.ABORTED, measured,
                                 f"nothing grasped: the fingers stopped at {measured:.4f} m, "
                                 f"not within {self.tolerance} m of {self.width} m")
        elif self.commanded == self._end and reached:
            self._finish(Outcome.SUCCEEDED, measured, "")
        elif self._stopped(time) and abs(measured - self.commanded) > self.tolerance:
            self._finish(Outcome.ABORTED, measured,
                         f"blocked at {measured:.4f} m before reaching {self.width} m")
        if self.outcome is None and time > self.deadline:
            self._finish(Outcome.ABORTED, measured,
                         f"width {self.width} m not reached by the deadline (at "
                         f"{measured:.4f} m)")

    def stop(self, outcome: Outcome, measured: float, message: str) -> None:
        """End the goal from outside (cancel, preemption, shutdown); the fingers hold."""
        self._finish(outcome, measured, message)

    @property
    def hold_width(self) -> float:
        """Opening to command once the goal is over [m].

        A successful move holds its width, a successful grasp keeps squeezing towards the
        limit; any other end holds the fingers where they stopped.
        """
        if self.outcome is Outcome.SUCCEEDED:
            return self._end
        return min(max(self.final_width, 0.0), self._max_width)

    def _stopped(self, time: float) -> bool:
        """Whether the fingers moved less than STALL_FRACTION of the ramp over the window."""
        t0, w0 = self._history[0]
        if time - t0 < STALL_WINDOW_S:
            return False
        moved = abs(self._history[-1][1] - w0)
        return moved < STALL_FRACTION * self.speed * (time - t0)

    def _finish(self, outcome: Outcome, measured: float, message: str) -> None:
        if self.outcome is None:
            self.outcome, self.final_width, self.message = outcome, measured, message
