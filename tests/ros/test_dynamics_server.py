"""dynamics_server with the shipped SQPD-Net checkpoint: the service answers exactly what the
in-process rollout computes, for ABSOLUTE and OBJECT_RELATIVE multi-step requests."""

from __future__ import annotations

import numpy as np
import pytest

from sqpd_core.cell import CellGeometry
from sqpd_core.dynamics import create_backend, flat_poses, parse_request, rollout
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.conversions import superquadric_arrays, superquadric_msg

pytestmark = pytest.mark.ros
TABLE_Z = CellGeometry.table_z


def _objects() -> list:
    quat = [0.0, 0.0, np.sin(0.2), np.cos(0.2)]
    return [superquadric_msg(0, [0.40, 0.00, TABLE_Z + 0.03], quat, [0.03, 0.04, 0.03], 0.2, 0.2),
            superquadric_msg(1, [0.48, 0.06, TABLE_Z + 0.05], [0, 0, 0, 1.0], [0.03, 0.03, 0.05],
                             0.2, 1.0)]


@pytest.mark.parametrize("frame", [PredictPush.Request.ABSOLUTE,
                                   PredictPush.Request.OBJECT_RELATIVE])
def test_service_matches_the_in_process_rollout(launch, ros, frame: int) -> None:
    server = launch("dynamics_server", "--ros-args", "-p", "backend:=sqpdnet",
                    "-p", f"table_z:={TABLE_Z}")
    client = ros.node.create_client(PredictPush, "/sqpd/predict_push")
    assert ros.spin_until(client.service_is_ready, 60.0), server.log()
    rng = np.random.default_rng(frame)
    k, h = 6, 3
    if frame == PredictPush.Request.ABSOLUTE:
        actions = np.column_stack([rng.uniform(0.3, 0.35, k * h), rng.uniform(-0.02, 0.02, k * h),
                                   np.full(k * h, TABLE_Z + 0.02), rng.uniform(-0.3, 0.3, k * h)])
    else:  # object index, yaw, height above the table, standoff
        actions = np.column_stack([rng.integers(0, 2, k * h), rng.uniform(-np.pi, np.pi, k * h),
                                   np.full(k * h, 0.02), np.full(k * h, 0.06)])
    objects = _objects()
    request = PredictPush.Request(objects=objects, action_frame=frame, horizon=h,
                                  actions=actions.reshape(-1))
    response = ros.call(client, request)
    assert response.success, response.message
    got = np.asarray(response.poses).reshape(k, h, 2, 7)

    arrays = superquadric_arrays(objects)
    parsed = parse_request(arrays["positions"], arrays["quaternions"], arrays["sizes"],
                           arrays["e1"], arrays["e2"], frame, h, actions.reshape(-1),
                           table_z=TABLE_Z, max_objects=16, max_rows=20000)
    model = create_backend("sqpdnet")
    expected = flat_poses(rollout(model, parsed))
    np.testing.assert_allclose(got[..., :3], expected[..., :3], atol=1e-6)
    dots = np.abs(np.sum(got[..., 3:] * expected[..., 3:], axis=-1))  # q ~ -q
    np.testing.assert_allclose(dots, 1.0, atol=1e-6)
    moved = np.linalg.norm(got[:, -1, :, :2] - got[:, 0, :, :2], axis=-1)
    assert moved.max() > 1e-3, "the learned model predicts motion over the horizon"
