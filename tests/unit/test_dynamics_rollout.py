"""PredictPush request validation and multi-step rollouts (sqpd_core.dynamics).

Every bound of :func:`parse_request` is tested on both sides: the largest accepted value and the
first rejected one, and every rejection's message must name the offending field (the README's
promise to service callers). Hypothesis adds two properties: any valid request parses, and any
single-field corruption of one is refused with a RequestError naming that field.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sqpd_core.dynamics import (
    ActionFrame,
    ObjectSet,
    PushBatch,
    RequestError,
    create_backend,
    flat_poses,
    parse_request,
    rollout,
)
from sqpd_core.dynamics.rollout import E_RANGE, QUAT_NORM_TOL
from sqpd_core.geometry import make_pose, quat_to_matrix, rot_z

LIMITS = {"table_z": 0.5, "max_objects": 8, "max_rows": 1000}
OBJECT_FIELDS = ("positions", "quaternions", "sizes", "e1", "e2")
# Field name in the request -> its name in RequestError messages.
MESSAGE_NAME = {"positions": "pose.position", "quaternions": "pose.orientation",
                "sizes": "size", "e1": "e1", "e2": "e2"}
HYPOTHESIS = settings(max_examples=150, deadline=None, database=None)


def _fields(n: int = 2) -> dict:
    return {
        "positions": np.array([[0.1 * i, 0.0, 0.03] for i in range(n)]),
        "quaternions": np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        "sizes": np.full((n, 3), 0.03),
        "e1": np.full(n, 0.2),
        "e2": np.full(n, 1.0),
        "action_frame": 0,
        "horizon": 1,
        "actions": np.array([0.0, -0.1, 0.02, np.pi / 2]),
    }


def _parse(n: int = 2, **changes):
    fields = _fields(n) | changes
    return parse_request(*fields.values(), **LIMITS)


def _rejects(start: str, n: int = 2, **changes) -> None:
    """The request is refused with a message that *starts* with ``start`` (the field first)."""
    with pytest.raises(RequestError, match="^" + re.escape(start)):
        _parse(n, **changes)


def _with(field: str, index: tuple, value: float, n: int = 2) -> np.ndarray:
    """A copy of the default ``field`` with one entry replaced."""
    array = _fields(n)[field].astype(np.float64).copy()
    array[index] = value
    return array


# --- the exponents: [0.2, 1.7], both ends included ---------------------------------------------

@pytest.mark.parametrize("name", ["e1", "e2"])
@pytest.mark.parametrize("value", [0.2 - 1e-9, 0.1, 0.0, -0.5, 1.7 + 1e-9, 1.71, 2.0, 5.0, 10.0])
def test_exponents_outside_the_range_are_rejected(name: str, value: float) -> None:
    _rejects(f"objects[1].{name} = {value:.6g} is outside [0.2, 1.7]",
             **{name: _with(name, 1, value)})


@pytest.mark.parametrize("name", ["e1", "e2"])
@pytest.mark.parametrize("value", [0.2, 0.2 + 1e-9, 1.0, 1.7 - 1e-9, 1.7])
def test_exponents_inside_the_range_and_on_its_ends_are_accepted(name: str, value: float) -> None:
    request = _parse(**{name: _with(name, 0, value)})
    assert getattr(request.objects, name)[0] == value


def test_the_exponent_range_is_the_papers() -> None:
    assert E_RANGE == (0.2, 1.7)


# --- sizes: every half-extent > 0 --------------------------------------------------------------

@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("value", [0.0, -0.0, -1e-9, -0.01])
def test_sizes_that_are_not_positive_are_rejected(axis: int, value: float) -> None:
    _rejects("objects[1].size", sizes=_with("sizes", (1, axis), value))


def test_tiny_positive_sizes_are_accepted() -> None:
    assert _parse(sizes=_with("sizes", (0, 2), 1e-9)).objects.sizes[0, 2] == 1e-9


# --- quaternions: unit within QUAT_NORM_TOL, then normalised -------------------------------------

@pytest.mark.parametrize("norm", [0.0, 0.5, 1 - 2 * QUAT_NORM_TOL, 1 + 2 * QUAT_NORM_TOL, 2.0])
def test_quaternions_off_unit_beyond_the_tolerance_are_rejected(norm: float) -> None:
    quats = _fields()["quaternions"].copy()
    quats[1] = norm * np.array([0.0, 0.0, np.sin(0.3), np.cos(0.3)])
    _rejects("objects[1].pose.orientation has norm", quaternions=quats)


@pytest.mark.parametrize("norm", [1 - 0.5 * QUAT_NORM_TOL, 1 + 0.5 * QUAT_NORM_TOL])
def test_slightly_off_unit_quaternions_are_accepted_and_normalised(norm: float) -> None:
    unit = np.array([0.1, -0.2, np.sin(0.3), np.cos(0.3)])
    unit /= np.linalg.norm(unit)
    quats = _fields()["quaternions"].copy()
    quats[0] = norm * unit
    rotation = _parse(quaternions=quats).objects.poses[0, :3, :3]
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rotation, quat_to_matrix(unit), atol=1e-12)


# --- non-finite numbers: every float field ------------------------------------------------------

@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize(("field", "index"), [
    ("positions", (1, 0)), ("positions", (1, 2)), ("quaternions", (1, 3)),
    ("quaternions", (1, 0)), ("sizes", (1, 1)), ("e1", 1), ("e2", 1),
])
def test_non_finite_object_fields_are_rejected(field: str, index: tuple, bad: float) -> None:
    _rejects(f"objects[1].{MESSAGE_NAME[field]} is not finite", **{field: _with(field, index, bad)})


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("frame", [0, 1])
@pytest.mark.parametrize("column", [0, 1, 2, 3])
def test_non_finite_actions_are_rejected_in_either_frame(bad: float, frame: int,
                                                         column: int) -> None:
    actions = np.tile([0.0, 0.1, 0.02, 0.05], 3)
    actions[4 * 2 + column] = bad
    _rejects("actions row 2 is not finite", action_frame=frame, actions=actions)


# --- actions: length, K*H limit, horizon ---------------------------------------------------------

@pytest.mark.parametrize(("horizon", "size"), [(1, 3), (1, 5), (1, 7), (2, 4), (2, 12), (3, 8)])
def test_action_lengths_that_are_not_whole_sequences_are_rejected(horizon: int,
                                                                  size: int) -> None:
    _rejects(f"actions has {size} numbers, not a multiple of 4*horizon = {4 * horizon}",
             horizon=horizon, actions=np.zeros(size))


def test_empty_actions_are_rejected() -> None:
    _rejects("actions is empty; send K*H rows of 4 numbers", actions=np.zeros(0))


@pytest.mark.parametrize("horizon", [1, 4])
def test_k_times_h_up_to_max_rows_is_accepted_and_beyond_rejected(horizon: int) -> None:
    rows = LIMITS["max_rows"]
    assert _parse(horizon=horizon, actions=np.zeros(4 * rows)).actions.shape == (
        rows // horizon, horizon, 4)
    _rejects(f"K*H = {rows + horizon} action rows exceed the limit of {rows}",
             horizon=horizon, actions=np.zeros(4 * (rows + horizon)))


def test_horizon_zero_means_one_and_actions_reshape_row_major() -> None:
    actions = np.arange(24, dtype=float)
    assert _parse(horizon=0, actions=actions).actions.shape == (6, 1, 4)
    assert _parse(horizon=1, actions=actions).actions.shape == (6, 1, 4)
    request = _parse(horizon=3, actions=actions)
    assert request.actions.shape == (2, 3, 4)
    np.testing.assert_array_equal(request.actions[1, 0], [12, 13, 14, 15])


@pytest.mark.parametrize("frame", [2, 7, 255])
def test_unknown_action_frames_are_rejected(frame: int) -> None:
    _rejects(f"action_frame = {frame}; expected ABSOLUTE (0) or OBJECT_RELATIVE (1)",
             action_frame=frame)


# --- OBJECT_RELATIVE rows: index, height, standoff -----------------------------------------------

def _relative(row: list[float], rows: int = 3, bad_row: int = 1) -> np.ndarray:
    actions = np.tile([0.0, 0.3, 0.02, 0.05], (rows, 1))
    actions[bad_row] = row
    return actions.reshape(-1)


@pytest.mark.parametrize("index", [2.0, 9.0, -1.0, -0.5, 0.5, 1.0001, 1e9])
def test_object_indices_out_of_range_negative_or_fractional_are_rejected(index: float) -> None:
    _rejects(f"actions row 1: object index {index:.6g} is not one of 0..1",
             action_frame=1, actions=_relative([index, 0.0, 0.01, 0.05]))


def test_every_valid_object_index_is_accepted() -> None:
    request = _parse(action_frame=1, actions=_relative([1.0, 0.0, 0.01, 0.05]))
    assert request.frame is ActionFrame.OBJECT_RELATIVE
    assert request.actions[:, 0, 0].tolist() == [0.0, 1.0, 0.0]


@pytest.mark.parametrize("column", [2, 3])
@pytest.mark.parametrize("value", [-1e-9, -0.01])
def test_negative_height_or_standoff_is_rejected(column: int, value: float) -> None:
    row = [0.0, 0.0, 0.01, 0.05]
    row[column] = value
    _rejects("actions row 1: height and standoff must be >= 0 [m]",
             action_frame=1, actions=_relative(row))


def test_zero_height_and_standoff_are_accepted() -> None:
    assert _parse(action_frame=1, actions=_relative([1.0, 0.0, 0.0, 0.0])).num_sequences == 3


def test_absolute_rows_may_have_any_finite_numbers() -> None:
    """Index/height/standoff checks belong to OBJECT_RELATIVE only."""
    actions = np.array([-3.0, -0.2, -0.01, 0.5])
    np.testing.assert_array_equal(_parse(actions=actions).actions[0, 0], actions)


# --- the scene size ----------------------------------------------------------------------------

def test_scenes_up_to_max_objects_are_accepted_and_larger_or_empty_rejected() -> None:
    limit = LIMITS["max_objects"]
    assert _parse(limit).objects.num_objects == limit
    assert _parse(1).objects.num_objects == 1
    _rejects(f"objects: {limit + 1} objects exceed the limit of {limit}", limit + 1)
    _rejects("objects: the scene is empty; send at least one object", 0)


def test_the_table_height_travels_with_the_scene() -> None:
    fields = _fields()
    request = parse_request(*fields.values(), table_z=0.731, max_objects=8, max_rows=10)
    assert request.objects.table_z == 0.731


# --- properties (hypothesis) ---------------------------------------------------------------------

finite = st.floats(-2.0, 2.0, allow_nan=False)


@st.composite
def valid_requests(draw) -> dict:
    """Fields of a valid request (as parse_request takes them) and its (K, H)."""
    n = draw(st.integers(1, LIMITS["max_objects"]))
    directions = draw(st.lists(st.tuples(*[st.floats(-1, 1)] * 4).filter(
        lambda q: np.linalg.norm(q) > 0.1), min_size=n, max_size=n))
    quats = np.array(directions) / np.linalg.norm(directions, axis=1, keepdims=True)
    scale = draw(st.floats(1 - 0.9 * QUAT_NORM_TOL, 1 + 0.9 * QUAT_NORM_TOL))
    frame = draw(st.sampled_from([0, 1]))
    horizon = draw(st.integers(0, 4))
    k = draw(st.integers(1, 5))
    rows = k * max(horizon, 1)
    if frame == 0:
        actions = draw(st.lists(st.tuples(finite, finite, finite, finite),
                                min_size=rows, max_size=rows))
    else:
        actions = draw(st.lists(st.tuples(st.integers(0, n - 1).map(float), finite,
                                          st.floats(0.0, 0.1), st.floats(0.0, 0.2)),
                                min_size=rows, max_size=rows))
    return {
        "positions": np.array(draw(st.lists(st.tuples(finite, finite, finite),
                                            min_size=n, max_size=n))),
        "quaternions": quats * scale,
        "sizes": np.array(draw(st.lists(st.tuples(*[st.floats(1e-4, 0.5)] * 3),
                                        min_size=n, max_size=n))),
        "e1": np.array(draw(st.lists(st.floats(*E_RANGE), min_size=n, max_size=n))),
        "e2": np.array(draw(st.lists(st.floats(*E_RANGE), min_size=n, max_size=n))),
        "action_frame": frame,
        "horizon": horizon,
        "actions": np.array(actions, dtype=np.float64).reshape(-1),
    }


@HYPOTHESIS
@given(valid_requests())
def test_any_valid_request_parses(fields: dict) -> None:
    request = parse_request(*fields.values(), **LIMITS)
    n, h = len(fields["positions"]), max(fields["horizon"], 1)
    assert request.objects.num_objects == n
    assert request.actions.shape == (fields["actions"].size // (4 * h), h, 4)
    np.testing.assert_array_equal(request.actions.reshape(-1), fields["actions"])
    np.testing.assert_array_equal(request.objects.poses[:, :3, 3], fields["positions"])
    rotations = request.objects.poses[:, :3, :3]
    np.testing.assert_allclose(rotations @ rotations.transpose(0, 2, 1),
                               np.broadcast_to(np.eye(3), (n, 3, 3)), atol=1e-9)


@st.composite
def corrupted_requests(draw) -> tuple[dict, str]:
    """A valid request with exactly one field broken, and the name its refusal must start with."""
    fields = draw(valid_requests())
    n = len(fields["positions"])
    i = draw(st.integers(0, n - 1))
    bad_number = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    kind = draw(st.sampled_from(["nonfinite_object", "quaternion_norm", "size", "exponent",
                                 "action_frame", "nonfinite_action", "action_length",
                                 "too_many_rows", "object_index", "negative_distance",
                                 "too_many_objects"]))
    if kind == "nonfinite_object":
        field = draw(st.sampled_from(OBJECT_FIELDS))
        values = fields[field]
        flat = values.reshape(n, -1)
        flat[i, draw(st.integers(0, flat.shape[1] - 1))] = bad_number
        return fields, f"objects[{i}].{MESSAGE_NAME[field]}"
    if kind == "quaternion_norm":
        scale = draw(st.one_of(st.floats(0.0, 1 - 2 * QUAT_NORM_TOL),
                               st.floats(1 + 2 * QUAT_NORM_TOL, 1e3)))
        fields["quaternions"][i] *= scale
        return fields, f"objects[{i}].pose.orientation"
    if kind == "size":
        fields["sizes"][i, draw(st.integers(0, 2))] = draw(st.floats(-1.0, 0.0))
        return fields, f"objects[{i}].size"
    if kind == "exponent":
        name = draw(st.sampled_from(["e1", "e2"]))
        fields[name][i] = draw(st.one_of(st.floats(-10.0, E_RANGE[0], exclude_max=True),
                                         st.floats(E_RANGE[1], 10.0, exclude_min=True)))
        return fields, f"objects[{i}].{name}"
    if kind == "action_frame":
        fields["action_frame"] = draw(st.integers(2, 255))
        return fields, "action_frame"
    rows = fields["actions"].size // 4
    r = draw(st.integers(0, rows - 1))
    if kind == "nonfinite_action":
        fields["actions"][4 * r + draw(st.integers(0, 3))] = bad_number
        return fields, f"actions row {r}"
    if kind == "action_length":
        h = max(fields["horizon"], 1)
        cut = draw(st.integers(1, fields["actions"].size))
        fields["actions"] = fields["actions"][:-cut]
        if fields["actions"].size and fields["actions"].size % (4 * h) == 0:
            fields["actions"] = fields["actions"][:-1]  # keep it a broken length
        return fields, "actions"
    if kind == "too_many_rows":
        fields["horizon"] = 1
        fields["actions"] = np.zeros(4 * (LIMITS["max_rows"] + draw(st.integers(1, 100))))
        return fields, "K*H"
    if kind == "too_many_objects":
        extra = LIMITS["max_objects"] + 1 - n + draw(st.integers(0, 3))
        for name in OBJECT_FIELDS:
            fields[name] = np.concatenate([fields[name]] + [fields[name][:1]] * extra)
        return fields, "objects:"
    fields["action_frame"] = 1
    table = fields["actions"].reshape(rows, 4)
    table[:, 0] = 0.0
    table[:, 2:] = np.abs(table[:, 2:])
    if kind == "object_index":
        table[r, 0] = draw(st.one_of(st.integers(n, 100).map(float),
                                     st.integers(-100, -1).map(float),
                                     st.integers(0, n - 1).flatmap(
                                         lambda j: st.floats(j + 1e-3, j + 1 - 1e-3))))
        return fields, f"actions row {r}: object index"
    table[r, draw(st.sampled_from([2, 3]))] = draw(st.floats(-1.0, -1e-12))
    return fields, f"actions row {r}: height and standoff"


@HYPOTHESIS
@given(corrupted_requests())
def test_any_single_field_corruption_is_refused_naming_the_field(case: tuple[dict, str]) -> None:
    fields, name = case
    with pytest.raises(RequestError) as refusal:
        parse_request(*fields.values(), **LIMITS)
    assert str(refusal.value).startswith(name), (name, str(refusal.value))


# --- rollouts ----------------------------------------------------------------------------------

class _SlideAlongPush:
    """Test model: every object slides 1 cm along the push direction per push."""

    name = "slide"

    def predict(self, poses: np.ndarray, objects: ObjectSet, push: PushBatch) -> np.ndarray:
        out = poses.copy()
        step = 0.01 * np.stack([np.cos(push.yaw), np.sin(push.yaw)], axis=1)
        out[..., :2, 3] += step[:, None, :]
        return out


def test_object_relative_pushes_follow_the_predicted_object() -> None:
    """Row (index, yaw, height, standoff) starts behind the object's *predicted* centre."""
    request = _parse(action_frame=1, horizon=3,
                     actions=np.tile([1.0, 0.0, 0.02, 0.05], 3))
    starts = []

    class _Recorder(_SlideAlongPush):
        def predict(self, poses, objects, push):
            starts.append(push.start.copy())
            return super().predict(poses, objects, push)

    poses = rollout(_Recorder(), request)
    assert poses.shape == (1, 3, 2, 4, 4)
    for step, start in enumerate(starts):  # object 1 starts at x = 0.1 and moves 1 cm per step
        np.testing.assert_allclose(start, [[0.1 + 0.01 * step - 0.05, 0.0, 0.52]])
    np.testing.assert_allclose(poses[0, :, 1, 0, 3], [0.11, 0.12, 0.13])


def test_object_relative_start_is_behind_the_object_along_an_oblique_yaw() -> None:
    """centre - standoff * (cos yaw, sin yaw), at table_z + height."""
    yaw, height, standoff = 2.5, 0.015, 0.07
    request = _parse(action_frame=1, actions=np.array([1.0, yaw, height, standoff]))
    starts = []

    class _Recorder(_SlideAlongPush):
        def predict(self, poses, objects, push):
            starts.append(push.start.copy())
            np.testing.assert_array_equal(push.yaw, [yaw])
            return super().predict(poses, objects, push)

    rollout(_Recorder(), request)
    expected = [0.1 - standoff * np.cos(yaw), 0.0 - standoff * np.sin(yaw), 0.5 + height]
    np.testing.assert_allclose(starts[0], [expected], atol=1e-15)


def test_absolute_rows_are_the_pushes_and_the_model_sees_the_scene() -> None:
    rows = np.array([[0.3, -0.1, 0.52, 0.4], [0.2, 0.05, 0.53, -2.0],
                     [0.35, 0.0, 0.51, 3.0], [0.1, 0.1, 0.55, 1.0]])
    request = _parse(horizon=2, actions=rows.reshape(-1))
    calls = []

    class _Recorder(_SlideAlongPush):
        def predict(self, poses, objects, push):
            calls.append((objects, push.start.copy(), push.yaw.copy()))
            return super().predict(poses, objects, push)

    poses = rollout(_Recorder(), request)
    assert len(calls) == 2  # one batched call per step
    for step, (objects, start, yaw) in enumerate(calls):
        assert objects is request.objects
        np.testing.assert_array_equal(start, rows.reshape(2, 2, 4)[:, step, :3])
        np.testing.assert_array_equal(yaw, rows.reshape(2, 2, 4)[:, step, 3])
    # every object slid 1 cm along each push of its sequence
    slide = 0.01 * np.stack([np.cos(rows[:, 3]), np.sin(rows[:, 3])], axis=1).reshape(2, 2, 2)
    np.testing.assert_allclose(poses[:, -1, :, :2, 3] - request.objects.poses[:, :2, 3],
                               slide.sum(axis=1)[:, None, :].repeat(2, axis=1), atol=1e-15)


def test_flat_poses_are_position_then_unit_quaternion_xyzw() -> None:
    yaw = 0.7
    pose = make_pose(rot_z(yaw), [0.4, -0.1, 0.27])
    rows = flat_poses(np.stack([pose, np.eye(4)])[None])
    assert rows.shape == (1, 2, 7)
    np.testing.assert_allclose(rows[0, 0, :3], [0.4, -0.1, 0.27])
    q = rows[0, 0, 3:] * np.sign(rows[0, 0, 6])  # q ~ -q
    np.testing.assert_allclose(q, [0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)], atol=1e-15)
    np.testing.assert_allclose(np.abs(rows[0, 1, 3:]), [0.0, 0.0, 0.0, 1.0], atol=1e-15)


def test_static_backend_rollout_keeps_every_pose() -> None:
    request = _parse(horizon=2, actions=np.tile([0.0, 0.0, 0.02, 0.0], 6))
    poses = rollout(create_backend("static"), request)
    assert poses.shape == (3, 2, 2, 4, 4)
    np.testing.assert_array_equal(poses, np.broadcast_to(request.objects.poses, poses.shape))
    assert request.frame is ActionFrame.ABSOLUTE


def test_unknown_backend_names_the_alternatives() -> None:
    with pytest.raises(ValueError, match="available: .*static"):
        create_backend("nope")
