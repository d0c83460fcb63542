"""sqpd_ros.sim_gripper without physics: the ramp and the outcome rules on scripted fingers.

The fingers here follow the commanded opening exactly, except that an object of width
``obstacle`` stops them when closing (what the PyBullet fingers do, minus the lag). The cases
the simulated cell cannot set up easily (a move blocked by an object, a grasp that holds) are
covered here; the rest is tested over DDS in test_sim_bridge.py.
"""

from __future__ import annotations

import pytest

from sqpd_ros.sim_gripper import GripperMotion, Outcome, goal_error

DT = 1.0 / 240.0  # physics step [s]
STEPS = 4  # per tick
MAX = 0.08


def _run(motion: GripperMotion, start: float, obstacle: float = 0.0) -> tuple[float, int]:
    """Tick until the motion ends; (measured width, ticks taken)."""
    width, time, ticks = start, 0.0, 0
    while motion.outcome is None:
        for _ in range(STEPS):
            width = max(motion.command(DT), obstacle)
            time += DT
        motion.update(time, width)
        ticks += 1
        assert ticks < 10_000
    return width, ticks


def test_move_takes_distance_over_speed() -> None:
    motion = GripperMotion(0.02, 0.05, 0.001, grasp=False, start_width=MAX, start_time=0.0,
                           max_width=MAX)
    width, ticks = _run(motion, MAX)
    assert motion.outcome is Outcome.SUCCEEDED and width == pytest.approx(0.02)
    assert ticks * STEPS * DT == pytest.approx(0.06 / 0.05, abs=STEPS * DT)
    assert motion.hold_width == pytest.approx(0.02)


def test_move_blocked_by_an_object_aborts_and_holds() -> None:
    motion = GripperMotion(0.0, 0.05, 0.0, grasp=False, start_width=MAX, start_time=0.0,
                           max_width=MAX)
    width, _ = _run(motion, MAX, obstacle=0.04)
    assert motion.outcome is Outcome.ABORTED and "blocked at 0.0400" in motion.message
    assert motion.final_width == pytest.approx(0.04) and motion.hold_width == pytest.approx(0.04)


def test_grasp_holds_an_object_within_epsilon_and_keeps_squeezing() -> None:
    motion = GripperMotion(0.042, 0.05, 0.005, grasp=True, start_width=MAX, start_time=0.0,
                           max_width=MAX)
    _run(motion, MAX, obstacle=0.04)
    assert motion.outcome is Outcome.SUCCEEDED and motion.final_width == pytest.approx(0.04)
    assert motion.hold_width == 0.0, "a held grasp keeps closing on the object"


def test_grasp_of_the_wrong_width_aborts() -> None:
    motion = GripperMotion(0.03, 0.05, 0.005, grasp=True, start_width=MAX, start_time=0.0,
                           max_width=MAX)
    _run(motion, MAX, obstacle=0.04)
    assert motion.outcome is Outcome.ABORTED and "nothing grasped" in motion.message


def test_stop_ends_the_goal_once() -> None:
    motion = GripperMotion(0.0, 0.05, 0.0, grasp=False, start_width=MAX, start_time=0.0,
                           max_width=MAX)
    motion.command(DT)
    motion.stop(Outcome.CANCELED, 0.079, "canceled")
    motion.stop(Outcome.ABORTED, 0.05, "later")
    assert (motion.outcome, motion.final_width, motion.hold_width) == (Outcome.CANCELED, 0.079,
                                                                       0.079)
    assert motion.command(DT) == motion.commanded, "an ended goal no longer ramps"


@pytest.mark.parametrize(("goal", "fragment"), [
    ((0.09, 0.1, 0.0, 0.0), "width must be in [0, 0.08] m"),
    ((-0.001, 0.1, 0.0, 0.0), "width must be in"),
    ((0.04, 0.0, 0.0, 0.0), "speed must be in (0, 0.4] m/s"),
    ((0.04, 0.5, 0.0, 0.0), "speed must be in"),
    ((0.04, 0.1, -1.0, 0.0), "force and tolerance must be >= 0"),
    ((float("nan"), 0.1, 0.0, 0.0), "width must be finite"),
])
def test_invalid_goals_are_named(goal: tuple[float, ...], fragment: str) -> None:
    assert fragment in goal_error(*goal, max_width=MAX, max_speed=0.4)
    assert goal_error(0.04, 0.1, 0.0, 0.0, max_width=MAX, max_speed=0.4) == ""
