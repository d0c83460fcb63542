"""≥ 1000 generated malformed PredictPush requests, then a valid one, against a live server.

Every malformed request must be answered with success=false and a message that names the
offending field (e.g. ``objects[2].e1``, ``actions row 7``), and the server must still answer the
valid request afterwards (it never dies).
"""

from __future__ import annotations

import numpy as np
import pytest

from sqpd_interfaces.srv import PredictPush
from sqpd_ros.conversions import superquadric_msg

pytestmark = pytest.mark.ros

MAX_ROWS = 5000  # the server is started with this max_action_rows
MAX_WORK = 2000  # ... and this compute budget (K*H*N); every valid request here is below it


def _valid(rng: np.random.Generator) -> PredictPush.Request:
    n = int(rng.integers(1, 5))
    quats = rng.normal(size=(n, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    objects = [superquadric_msg(i, [0.4 + 0.1 * i, 0.0, 0.27], quats[i], [0.03, 0.03, 0.03],
                                0.2, 1.0) for i in range(n)]
    k, h = int(rng.integers(1, 20)), int(rng.integers(1, 4))
    actions = np.column_stack([rng.uniform(0.2, 0.6, k * h), rng.uniform(-0.2, 0.2, k * h),
                               np.full(k * h, 0.27), rng.uniform(-np.pi, np.pi, k * h)])
    return PredictPush.Request(objects=objects, action_frame=PredictPush.Request.ABSOLUTE,
                               horizon=h, actions=actions.reshape(-1))


def _corrupt(request: PredictPush.Request, kind: str, rng: np.random.Generator) -> str:
    """Break ``request`` in place in the way named by ``kind``; return the field name that the
    refusal's message must contain (the names of the service's messages, see the README)."""
    i = int(rng.integers(len(request.objects)))
    obj = request.objects[i]
    bad_number = [np.nan, np.inf, -np.inf][int(rng.integers(3))]
    actions = np.asarray(request.actions)
    if kind == "nonfinite_pose":
        setattr(obj.pose.position, "xyz"[int(rng.integers(3))], bad_number)
        return f"objects[{i}].pose.position"
    if kind == "nonfinite_quaternion":
        setattr(obj.pose.orientation, "xyzw"[int(rng.integers(4))], bad_number)
        return f"objects[{i}].pose.orientation"
    if kind == "nonfinite_shape":
        if rng.random() < 0.5:
            obj.size[int(rng.integers(3))] = bad_number
            return f"objects[{i}].size"
        name = ["e1", "e2"][int(rng.integers(2))]
        setattr(obj, name, bad_number)
        return f"objects[{i}].{name}"
    if kind == "nonfinite_action":
        j = int(rng.integers(actions.size))
        actions[j] = bad_number
        request.actions = actions
        return f"actions row {j // 4}"
    if kind == "bad_quaternion":
        scale = rng.choice([0.0, rng.uniform(0.0, 0.99), rng.uniform(1.01, 100.0)])
        q = obj.pose.orientation
        q.x, q.y, q.z, q.w = (v * scale for v in (q.x, q.y, q.z, q.w))
        return f"objects[{i}].pose.orientation"
    if kind == "e_out_of_range":
        value = rng.choice([rng.uniform(-5.0, 0.19), rng.uniform(1.71, 10.0)])
        name = ["e1", "e2"][int(rng.integers(2))]
        setattr(obj, name, float(value))
        return f"objects[{i}].{name}"
    if kind == "nonpositive_size":
        obj.size[int(rng.integers(3))] = -rng.uniform(0.0, 0.1) if rng.random() < 0.8 else 0.0
        return f"objects[{i}].size"
    if kind == "wrong_action_length":
        cut = int(rng.integers(1, 4 * request.horizon))
        request.actions = actions[:-cut] if cut < actions.size else actions[:0]
        return "actions"
    if kind == "unknown_object_index":
        n = len(request.objects)
        rows = actions.reshape(-1, 4)
        rows[:, 0] = 0
        r = int(rng.integers(len(rows)))
        rows[r, 0] = rng.choice([n, n + 7, -1, 0.5])
        request.action_frame = PredictPush.Request.OBJECT_RELATIVE
        request.actions = rows.reshape(-1)
        return f"actions row {r}: object index"
    if kind == "huge_k":
        request.horizon = 1
        request.actions = np.zeros(4 * (MAX_ROWS + int(rng.integers(1, 10**5))))
        return "K*H"
    if kind == "over_budget":  # K*H within max_action_rows, K*H*N above max_work
        n = len(request.objects)
        rows = int(rng.integers(MAX_WORK // n + 1, MAX_ROWS + 1))
        request.horizon = 1
        request.actions = np.tile(actions[:4], rows)
        return "compute budget max_work"
    if kind == "negative_height_or_standoff":
        rows = actions.reshape(-1, 4)
        rows[:, 0] = 0
        rows[:, 2:] = np.abs(rows[:, 2:])
        r = int(rng.integers(len(rows)))
        rows[r, 2 + int(rng.integers(2))] = -rng.uniform(1e-6, 1.0)
        request.action_frame = PredictPush.Request.OBJECT_RELATIVE
        request.actions = rows.reshape(-1)
        return f"actions row {r}: height and standoff"
    if kind == "bad_action_frame":
        request.action_frame = int(rng.integers(2, 256))
        return "action_frame"
    if kind == "empty_scene":
        request.objects = []
        return "objects"
    raise AssertionError(kind)


KINDS = ["nonfinite_pose", "nonfinite_quaternion", "nonfinite_shape", "nonfinite_action",
         "bad_quaternion", "e_out_of_range", "nonpositive_size", "wrong_action_length",
         "unknown_object_index", "huge_k", "over_budget", "negative_height_or_standoff",
         "bad_action_frame", "empty_scene"]


def test_malformed_requests_are_answered_and_the_server_keeps_serving(launch, ros) -> None:
    server = launch("dynamics_server", "--ros-args", "-p", "backend:=static",
                    "-p", f"max_action_rows:={MAX_ROWS}", "-p", f"max_work:={MAX_WORK}")
    client = ros.node.create_client(PredictPush, "/sqpd/predict_push")
    assert ros.spin_until(client.service_is_ready, 30.0), server.log()

    rng = np.random.default_rng(2026)
    failures = []
    for i in range(1020):
        kind = KINDS[i % len(KINDS)]
        request = _valid(rng)
        field = _corrupt(request, kind, rng)
        response = ros.call(client, request)
        if response.success or field not in response.message:
            failures.append((kind, field, response.message))
    assert failures == []
    assert server.alive()
    valid = _valid(rng)
    response = ros.call(client, valid)
    assert response.success, response.message
    assert len(response.poses) == (len(valid.actions) // 4) * len(valid.objects) * 7
