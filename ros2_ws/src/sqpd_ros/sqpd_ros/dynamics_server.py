"""dynamics_server: serves /sqpd/predict_push (sqpd_interfaces/srv/PredictPush).

Thin adapter: request message -> sqpd_core.dynamics.parse_request -> rollout -> flat poses.
Every bad request is answered with success=false and a message; the node keeps serving.
"""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path

import numpy as np
from rclpy.node import Node

from sqpd_core.cell import CellGeometry
from sqpd_core.dynamics import (
    RequestError,
    available_backends,
    create_backend,
    flat_poses,
    parse_request,
    rollout,
)
from sqpd_core.dynamics.registry import (
    DEFAULT_PRECISION,
    DEVICES,
    PRECISIONS,
    cuda_available,
    is_learned,
    torch_threads,
)
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.conversions import superquadric_arrays
from sqpd_ros.runner import ParameterError, declare, run_node

#: Range of the table_z parameter [m]: from below the robot base to above the arm's reach.
TABLE_Z_BOUNDS = (-1.0, 1.5)


class DynamicsServer(Node):
    """Owns one dynamics backend and answers PredictPush requests with it."""

    def __init__(self) -> None:
        super().__init__("dynamics_server")
        param = partial(declare, self)
        backend = param("backend", "sqpdnet", "dynamics model", choices=available_backends())
        checkpoint = param("checkpoint", "", "checkpoint file of a learned backend (sqpdnet, mlp); "
                           "'' = the one shipped in sqpd_core/assets",
                           constraints="'' or an existing checkpoint of the chosen backend; "
                           "'' for the other backends")
        precision = param("precision", DEFAULT_PRECISION, "inference precision of a learned "
                          "backend; auto = bfloat16 where the device runs it natively "
                          "(AVX512-BF16/AMX CPUs, CUDA >= sm_80), else float32",
                          choices=PRECISIONS)
        threads = param("num_threads", 0, "torch threads of a learned backend; 0 = every CPU "
                        "this process may use", bounds=(0, 256))
        device = param("device", "cpu", "where a learned backend runs (cuda needs a CUDA build "
                       "of torch and a GPU)", choices=DEVICES)
        self._table_z = param("table_z", CellGeometry.table_z,
                              "table top height in the base frame [m]; measure it on the real "
                              "cell", bounds=TABLE_Z_BOUNDS)
        self._max_objects = param("max_objects", 16, "largest scene accepted per request (N)",
                                  bounds=(1, 64))
        self._max_rows = param("max_action_rows", 20000, "largest K*H accepted per request",
                               bounds=(1, 1_000_000))
        self._model = _create_model(self, backend, checkpoint, {
            "precision": precision, "num_threads": threads, "device": device})
        self._service = self.create_service(PredictPush, "/sqpd/predict_push", self._on_predict)
        source = (f" from {checkpoint or 'the shipped checkpoint'} ({self._model.precision} on "
                  f"{self._model.device}, {torch_threads()} threads)" if is_learned(backend)
                  else "")
        self.get_logger().info(f"serving /sqpd/predict_push with backend '{backend}'{source}")

    def _on_predict(self, request: PredictPush.Request, response: PredictPush.Response):
        t0 = time.perf_counter()
        try:
            arrays = superquadric_arrays(request.objects)
            parsed = parse_request(
                arrays["positions"], arrays["quaternions"], arrays["sizes"], arrays["e1"],
                arrays["e2"], request.action_frame, request.horizon,
                np.asarray(request.actions, dtype=np.float64), table_z=self._table_z,
                max_objects=self._max_objects, max_rows=self._max_rows,
            )
            poses = rollout(self._model, parsed)
        except RequestError as err:
            response.success, response.message = False, str(err)
            self.get_logger().warn(f"rejected PredictPush: {err}")
            return response
        except Exception as err:  # a backend bug must not take the service down
            response.success, response.message = False, f"internal error: {err!r}"
            self.get_logger().error(f"PredictPush failed: {err!r}")
            return response
        k, h, n = poses.shape[:3]
        response.success, response.message = True, ""
        response.num_sequences, response.horizon, response.num_objects = k, h, n
        response.poses = flat_poses(poses).reshape(-1)
        response.compute_time_ms = (time.perf_counter() - t0) * 1e3
        return response


def _create_model(node: Node, backend: str, checkpoint: str, options: dict):
    """The backend, with ``options`` and ``checkpoint`` if it is learned.

    Raises:
        ParameterError: ``checkpoint`` is set for a backend that takes none, is not a file, or
            is not a checkpoint of ``backend``; or ``device`` is 'cuda' where torch has none.
    """
    if not is_learned(backend):
        if checkpoint:
            raise ParameterError(node, "checkpoint", checkpoint,
                                 f"'' (backend '{backend}' takes no checkpoint)")
        return create_backend(backend)
    if checkpoint and not Path(checkpoint).is_file():
        raise ParameterError(node, "checkpoint", checkpoint,
                             "'' (the shipped one) or an existing file")
    if options["device"] == "cuda" and not cuda_available():
        raise ParameterError(node, "device", "cuda",
                             "'cpu' (torch sees no CUDA device on this machine)")
    try:
        return create_backend(backend, checkpoint=checkpoint, **options)
    except Exception as err:  # torch.load raises many types on a file that is no checkpoint
        raise ParameterError(node, "checkpoint", checkpoint,
                             f"a {backend} checkpoint (loading it failed: {err!r})") from None


def main(args: list[str] | None = None) -> None:
    run_node(DynamicsServer, args)


if __name__ == "__main__":
    main()
