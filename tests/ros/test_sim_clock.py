"""sim_bridge is the cell's clock: /clock carries its simulated time; under use_sim_time every
stamp it publishes is that time, without it the stamps are the system clock's; the tick timer
keeps to real_time_factor (never faster), 0 runs it as fast as the CPU allows.

Rates are measured over a stretch of wall time on the shared test machine, so only bounds that
load cannot break are asserted (a paced bridge is never faster than its target); the measured
factors are printed.
"""

from __future__ import annotations

import time

import pytest
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

pytestmark = [pytest.mark.ros, pytest.mark.sim]


def _seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def _record(ros, wall_s: float) -> tuple[list[tuple[float, float]], list[float]]:
    """(wall time, /clock) pairs and /joint_states stamps [s] over ``wall_s`` of wall time,
    from the first /clock on."""
    clock: list[tuple[float, float]] = []
    states: list[float] = []
    ros.node.create_subscription(Clock, "/clock", lambda m: clock.append(
        (time.monotonic(), _seconds(m.clock))), 100)
    ros.node.create_subscription(JointState, "/joint_states",
                                 lambda m: states.append(_seconds(m.header.stamp)), 100)
    assert ros.spin_until(lambda: len(clock) > 0, 60.0), "no /clock"
    start = time.monotonic()
    ros.spin_until(lambda: time.monotonic() - start > wall_s, wall_s + 5.0)
    return clock, states


def _factor(clock: list[tuple[float, float]]) -> float:
    (w0, s0), (w1, s1) = clock[0], clock[-1]
    return (s1 - s0) / (w1 - w0)


def test_sim_time_stamps_and_pacing(launch, ros) -> None:
    proc = launch("sim_bridge", "--ros-args", "-p", "use_sim_time:=true",
                  "-p", "real_time_factor:=0.5", "-p", "num_objects:=1")
    clock, states = _record(ros, 6.0)
    sim = [s for _, s in clock]
    assert all(b > a for a, b in zip(sim, sim[1:], strict=False)), "sim time only advances"
    assert sim[0] < 3600.0, f"/clock is the simulated time, not the system's: {sim[0]}"
    # Every joint state is stamped with the /clock value of its tick (1/60 s apart).
    ticks = {round(s * 60) for s in sim}
    assert states and all(round(s * 60) in ticks for s in states if sim[0] <= s <= sim[-1])
    factor = _factor(clock)
    print(f"real_time_factor 0.5: measured {factor:.3f}")
    assert 0.0 < factor <= 0.5 * 1.1, factor
    assert "stamps from sim time" in proc.log()


def test_flat_out_and_system_clock_stamps(launch, ros) -> None:
    proc = launch("sim_bridge", "--ros-args", "-p", "real_time_factor:=0.0",
                  "-p", "num_objects:=1")
    clock, states = _record(ros, 6.0)
    print(f"real_time_factor 0 (flat out): measured {_factor(clock):.3f}")
    assert _factor(clock) > 0.0
    # Without use_sim_time the stamps are the system clock's, /clock still the simulation's.
    now = time.time()
    assert states and abs(states[-1] - now) < 30.0, (states[-1], now)
    assert clock[-1][1] < 3600.0
    assert "stamps from the system clock" in proc.log()


def test_pace_catches_up_late_calls_but_never_bursts() -> None:
    from sqpd_ros.sim_bridge_node import MAX_CATCH_UP, _Pace

    pace = _Pace(0.01)
    assert [pace.due(t) for t in (0.0, 0.0101, 0.0202)] == [1, 1, 1]
    assert pace.due(0.0505) == 3  # a late call runs the ticks that are due
    assert pace.due(0.051) == 0  # an early one none
    assert pace.due(0.06 + 0.01 * (MAX_CATCH_UP + 1)) == 1  # a long lag restarts the pace
    assert pace.due(0.07 + 0.01 * (MAX_CATCH_UP + 1) + 1e-4) == 1
    flat_out = _Pace(0.0)
    assert [flat_out.due(t) for t in (0.0, 0.0, 5.0)] == [1, 1, 1]
