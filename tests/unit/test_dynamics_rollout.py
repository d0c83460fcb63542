"""PredictPush request validation and multi-step rollouts (sqpd_core.dynamics)."""

from __future__ import annotations

import numpy as np
import pytest

from sqpd_core.dynamics import (
    ActionFrame,
    ObjectSet,
    PushBatch,
    RequestError,
    create_backend,
    parse_request,
    rollout,
)

LIMITS = {"table_z": 0.5, "max_objects": 8, "max_rows": 1000}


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


def _parse(**changes):
    fields = _fields() | changes
    return parse_request(*fields.values(), **LIMITS)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"positions": np.array([[np.nan, 0, 0], [0, 0, 0]])}, "objects[0].pose.position"),
        ({"quaternions": np.array([[0, 0, 0, 1.0], [0, 0, 0, 2]])}, "objects[1].pose.orientation"),
        ({"quaternions": np.array([[0, 0, 0, 1.0], [0, 0, 0, np.inf]])}, "not finite"),
        ({"sizes": np.array([[0.03, 0.03, 0.03], [0.03, -0.01, 0.03]])}, "objects[1].size"),
        ({"e1": np.array([0.2, 0.1])}, "objects[1].e1"),
        ({"e2": np.array([1.8, 1.0])}, "objects[0].e2"),
        ({"action_frame": 7}, "action_frame = 7"),
        ({"actions": np.array([0.0, 0.1, 0.2])}, "multiple of 4*horizon"),
        ({"actions": np.zeros(0)}, "actions is empty"),
        ({"actions": np.array([0.0, 0.1, 0.2, np.nan])}, "row 0 is not finite"),
        ({"actions": np.zeros(4 * 1001)}, "exceed the limit of 1000"),
        ({"action_frame": 1, "actions": np.array([2.0, 0.0, 0.01, 0.1])}, "object index 2"),
        ({"action_frame": 1, "actions": np.array([0.5, 0.0, 0.01, 0.1])}, "object index 0.5"),
        ({"action_frame": 1, "actions": np.array([0.0, 0.0, -0.01, 0.1])}, "must be >= 0"),
    ],
)
def test_bad_fields_are_rejected_with_a_message(changes: dict, message: str) -> None:
    with pytest.raises(RequestError, match=message.replace("[", r"\[").replace("*", r"\*")):
        _parse(**changes)


def test_empty_and_oversized_scenes_are_rejected() -> None:
    with pytest.raises(RequestError, match="empty"):
        parse_request(*_fields(0).values(), **LIMITS)
    with pytest.raises(RequestError, match="exceed the limit of 8"):
        parse_request(*_fields(9).values(), **LIMITS)


def test_horizon_zero_means_one_and_actions_reshape_row_major() -> None:
    actions = np.arange(24, dtype=float)
    assert _parse(horizon=0, actions=actions).actions.shape == (6, 1, 4)
    request = _parse(horizon=3, actions=actions)
    assert request.actions.shape == (2, 3, 4)
    np.testing.assert_array_equal(request.actions[1, 0], [12, 13, 14, 15])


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


def test_static_backend_rollout_keeps_every_pose() -> None:
    request = _parse(horizon=2, actions=np.tile([0.0, 0.0, 0.02, 0.0], 6))
    poses = rollout(create_backend("static"), request)
    assert poses.shape == (3, 2, 2, 4, 4)
    np.testing.assert_array_equal(poses, np.broadcast_to(request.objects.poses, poses.shape))
    assert request.frame is ActionFrame.ABSOLUTE


def test_unknown_backend_names_the_alternatives() -> None:
    with pytest.raises(ValueError, match="available: .*static"):
        create_backend("nope")
