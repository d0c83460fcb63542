"""Hypothesis fuzzing of the JointState and JointTrajectory decoders (issue 12, item 1).

No DDS traffic: the decoders are called as a delivery would call them.

* JointState: cloud_preprocessor's ``/joint_states`` callback on an in-process node (its real
  decoder, ``_arm_joints``). Any message must either give the 7 finite arm joints, in
  ``panda_joint1..7`` order, that the message names, or be refused with an ``InputError`` of
  kind ``joint_state_joints`` -- never another exception; and only accepted states enter the
  buffer the camera pose is read from.
* JointTrajectory: :func:`sim_bridge.cell.trajectory.validate_trajectory`, the validator
  behind sim_bridge's ``/<arm_id>_arm_controller/joint_trajectory`` callback, fed what that
  callback extracts from a message (names, times, per-point positions and velocities). It must
  return a trajectory that meets the controller contract or raise ``InvalidTrajectory``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from sim_bridge.cell.trajectory import InvalidTrajectory, validate_trajectory
from sqpd_core.kinematics import arm_model
from sqpd_ros.cloud_preprocessor import CloudPreprocessor
from sqpd_ros.conversions import InputError

pytestmark = pytest.mark.ros

ARM = arm_model("panda")
JOINTS = ARM.joint_names
LOWER, UPPER = np.array(ARM.limits.lower), np.array(ARM.limits.upper)
NAME_POOL = [*JOINTS, "panda_finger_joint1", "panda_finger_joint2", "fr3_joint1", "", "joint",
             "panda_joint8", "PANDA_JOINT1"]
JOINT_STATES = 600  # generated messages (the report's fuzz count)
TRAJECTORIES = 600  # generated per trajectory test
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)
NEAR_LIMITS = st.floats(-3.2, 4.0)  # straddles every Panda limit


@pytest.fixture(scope="module")
def preprocessor():
    """A cloud_preprocessor node with its default parameters (wrist camera, panda), never spun:
    the test calls its /joint_states callback directly."""
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = CloudPreprocessor()
    yield node
    node.destroy_node()
    rclpy.shutdown()


@st.composite
def joint_states(draw) -> JointState:
    """Mostly well-formed states broken in one or more ways: joints missing, duplicated,
    foreign or renamed, position counts that do not match the names, non-finite values."""
    names = draw(st.one_of(
        st.permutations([*JOINTS, "panda_finger_joint1", "panda_finger_joint2"]),
        st.lists(st.sampled_from(NAME_POOL), max_size=12),
        st.lists(st.text(max_size=12), max_size=10)))
    names = list(names)
    count = draw(st.one_of(st.just(len(names)), st.integers(0, 14)))
    positions = draw(st.lists(st.one_of(NEAR_LIMITS, ANY_FLOAT), min_size=count,
                              max_size=count))
    velocity = draw(st.lists(ANY_FLOAT, max_size=12))
    stamp = Time(sec=draw(st.integers(0, 2**31 - 1)), nanosec=draw(st.integers(0, 999_999_999)))
    return JointState(header=Header(stamp=stamp, frame_id=draw(st.text(max_size=8))),
                      name=names, position=positions, velocity=velocity)


def _expected_joints(msg: JointState) -> np.ndarray | None:
    """What the decoder must give, by the documented contract (None: it must refuse)."""
    if len(msg.name) != len(msg.position):
        return None
    given_ = {}
    for name, value in zip(msg.name, msg.position, strict=True):
        given_[name] = value  # the last of duplicated names counts
    if any(name not in given_ for name in JOINTS):
        return None
    q = np.array([given_[name] for name in JOINTS])
    return q if np.all(np.isfinite(q)) else None


@settings(max_examples=JOINT_STATES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(msg=joint_states())
def test_joint_state_decoding_refuses_or_returns_the_arm_joints(preprocessor, msg) -> None:
    expected = _expected_joints(msg)
    try:
        q = preprocessor._arm_joints(msg)
    except InputError as err:
        assert expected is None, (msg, err)
        assert err.kind == "joint_state_joints"
    else:
        assert expected is not None, msg
        np.testing.assert_array_equal(q, expected)
        assert q.dtype == np.float64 and q.shape == (7,)
    event("accepted" if expected is not None else "refused")
    preprocessor._states.clear()
    preprocessor._on_joint_state(msg)  # the callback: never raises
    assert len(preprocessor._states) == (expected is not None)  # only accepted states count


def _within(name: str) -> st.SearchStrategy[float]:
    j = JOINTS.index(name)
    return st.floats(float(LOWER[j]), float(UPPER[j]))


@st.composite
def trajectories(draw, ragged: bool) -> tuple[list[str], list[float], list[list[float]],
                                               list[list[float]] | None]:
    """(joint_names, times, positions per point, velocities per point or None) as sim_bridge's
    callback extracts them from a JointTrajectory. Half are valid trajectories (all 7 joints in
    any order, increasing times, positions within each joint's limits, a last point at rest),
    the others are arbitrary names, times and numbers; ``ragged`` lets points differ in
    length."""
    if not ragged and draw(st.booleans()):
        names = list(draw(st.permutations(JOINTS)))
        times = draw(st.lists(st.floats(0.0, 10.0), min_size=1, max_size=6, unique=True))
        positions = [[draw(_within(n)) for n in names] for _ in times]
        velocities = None
        if draw(st.booleans()):
            velocities = [[draw(st.floats(-3.0, 3.0)) for _ in names] for _ in times[1:]]
            velocities.append([0.0] * 7)
        return names, sorted(times), positions, velocities
    names = list(draw(st.one_of(st.permutations(JOINTS),
                                st.lists(st.sampled_from(NAME_POOL), max_size=9))))
    points = draw(st.integers(0, 6))
    times = draw(st.one_of(
        st.lists(st.floats(0.0, 10.0), min_size=points, max_size=points, unique=True).map(sorted),
        st.lists(st.one_of(st.floats(-1.0, 10.0), ANY_FLOAT), min_size=points,
                 max_size=points)))
    width = st.integers(5, 9) if ragged else st.just(len(names))
    value = st.one_of(NEAR_LIMITS, ANY_FLOAT)
    positions = [draw(st.lists(value, min_size=n, max_size=n)) for n in
                 (draw(width) for _ in range(points))]
    velocities = None
    if draw(st.booleans()):
        velocities = [draw(st.lists(value, min_size=n, max_size=n)) for n in
                      (draw(width) for _ in range(points))]
    return names, times, positions, velocities


def _check_trajectory(names, times, positions, velocities) -> None:
    try:
        result = validate_trajectory(names, times, positions, velocities, JOINTS, LOWER, UPPER)
    except InvalidTrajectory as err:
        event("refused")
        assert str(err)  # a reason for the log
        return
    event("accepted")
    t, q = result.times, result.positions
    assert sorted(names) == sorted(JOINTS)
    assert t.ndim == 1 and t.size >= 1 and t[0] >= 0.0 and np.all(np.diff(t) > 0.0)
    assert q.shape == (t.size, 7) and np.all(np.isfinite(q))
    assert np.all(q >= LOWER) and np.all(q <= UPPER)
    order = [names.index(j) for j in JOINTS]
    np.testing.assert_array_equal(q, np.asarray(positions, dtype=np.float64)[:, order])
    if result.velocities is not None:
        assert result.velocities.shape == q.shape and np.all(result.velocities[-1] == 0.0)
        assert all(math.isfinite(v) for v in result.velocities.ravel())


@settings(max_examples=TRAJECTORIES, deadline=None, database=None)
@given(trajectory=trajectories(ragged=False))
def test_trajectory_validation_refuses_or_meets_the_controller_contract(trajectory) -> None:
    _check_trajectory(*trajectory)


@settings(max_examples=TRAJECTORIES, deadline=None, database=None)
@given(trajectory=trajectories(ragged=True))
def test_trajectory_validation_refuses_points_of_different_lengths(trajectory) -> None:
    _check_trajectory(*trajectory)
