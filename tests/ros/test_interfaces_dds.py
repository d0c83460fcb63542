"""sqpd_interfaces messages and the PredictPush service across two OS processes over Fast DDS."""

from __future__ import annotations

import numpy as np
import pytest

from sqpd_interfaces.msg import SuperquadricArray
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.conversions import superquadric_msg

pytestmark = pytest.mark.ros


def _scene(rng: np.random.Generator, n: int) -> list:
    quats = rng.normal(size=(n, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    return [superquadric_msg(i, rng.uniform(-0.2, 0.2, 3), quats[i], rng.uniform(0.02, 0.08, 3),
                             rng.uniform(0.2, 1.7), rng.uniform(0.2, 1.7)) for i in range(n)]


def test_superquadric_array_round_trip_between_processes(launch, ros) -> None:
    echo = launch("objects_echo.py")
    received: list[SuperquadricArray] = []
    ros.node.create_subscription(SuperquadricArray, "/test/objects_out", received.append, 10)
    pub = ros.node.create_publisher(SuperquadricArray, "/test/objects_in", 10)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0, 30.0), echo.log()
    assert ros.spin_until(lambda: ros.node.count_publishers("/test/objects_out") > 0, 30.0)

    sent = SuperquadricArray(objects=_scene(np.random.default_rng(3), 4))
    sent.header.frame_id = "panda_link0"
    sent.header.stamp.sec = 42

    def _got_it() -> bool:
        pub.publish(sent)  # re-publish until the echo's subscription has matched ours
        return ros.spin_until(lambda: bool(received), 0.2)

    assert ros.spin_until(_got_it, 30.0), echo.log()
    back = received[0]
    assert back.header.frame_id == "panda_link0" and back.header.stamp.sec == 42
    assert [o.id for o in back.objects] == [1000, 1001, 1002, 1003]
    for a, b in zip(sent.objects, back.objects, strict=True):
        assert b.fit_error == 4.0
        np.testing.assert_array_equal(np.asarray(a.size), np.asarray(b.size))
        assert (a.e1, a.e2, a.pose) == (b.e1, b.e2, b.pose)


def test_predict_push_service_between_processes(launch, ros) -> None:
    server = launch("dynamics_server", "--ros-args", "-p", "backend:=static")
    client = ros.node.create_client(PredictPush, "/sqpd/predict_push")
    assert ros.spin_until(client.service_is_ready, 30.0), server.log()

    objects = _scene(np.random.default_rng(5), 3)
    k, h = 5, 2
    actions = np.tile([0.1, 0.0, 0.05, 0.3], k * h)
    request = PredictPush.Request(objects=objects, action_frame=PredictPush.Request.ABSOLUTE,
                                  horizon=h, actions=actions)
    response = ros.call(client, request)
    assert response.success, response.message
    assert (response.num_sequences, response.horizon, response.num_objects) == (k, h, 3)
    poses = np.asarray(response.poses).reshape(k, h, 3, 7)
    # The static backend predicts no motion: every step returns the initial poses.
    for i, obj in enumerate(objects):
        p, q = obj.pose.position, obj.pose.orientation
        np.testing.assert_allclose(poses[:, :, i, :3], np.broadcast_to([p.x, p.y, p.z], (k, h, 3)),
                                   atol=1e-12)
        quat = poses[:, :, i, 3:]
        dots = np.abs(quat @ np.array([q.x, q.y, q.z, q.w]))  # q and −q are the same rotation
        np.testing.assert_allclose(dots, 1.0, atol=1e-9)

    # A bad request is answered, not dropped, and the server keeps serving afterwards.
    bad = PredictPush.Request(objects=objects, horizon=h, actions=actions[:-1])
    response = ros.call(client, bad)
    assert not response.success and "multiple of 4*horizon" in response.message
    assert ros.call(client, request).success
    assert server.alive()
