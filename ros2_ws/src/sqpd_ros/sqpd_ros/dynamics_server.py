"""dynamics_server: serves /sqpd/predict_push (sqpd_interfaces/srv/PredictPush).

Thin adapter: request message -> sqpd_core.dynamics.parse_request -> rollout -> flat poses.
Every bad request is answered with success=false and a message; the node keeps serving.

Load: a request above the compute budget ``max_work`` (K*H*N object-steps) is refused with a
reason. An accepted one is cut into slices of at most ``slice_work`` object-steps and queued on a
:class:`~sqpd_ros.work_queue.FairWorkQueue`, whose one worker thread runs one slice of each
queued request in turn; the service callback is a coroutine in a reentrant callback group, so the
executor thread keeps taking, refusing and answering other requests while a large one computes.
A small request therefore waits at most one slice per request ahead of it. More than
``max_pending`` requests queued or computing are refused as busy.
"""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path

import numpy as np
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.task import Future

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
from sqpd_core.dynamics.rollout import PredictRequest, split_request
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.conversions import superquadric_arrays
from sqpd_ros.runner import ParameterError, declare, run_node
from sqpd_ros.work_queue import FairWorkQueue, QueueFullError

#: Range of the table_z parameter [m]: from below the robot base to above the arm's reach.
TABLE_Z_BOUNDS = (-1.0, 1.5)
#: Default compute budget per request [object-steps K*H*N]: 5 x the bench's largest case
#: (K=500, H=3, N=4) and 11 x a 9-object planning step (K=100, H=3); about 0.5-1 s of SQPD-Net
#: on 2 CPU cores (the cost of an object-step grows with N: 15-19 us at N <= 4, 33 us at N = 16).
DEFAULT_MAX_WORK = 30000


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
        self._max_work = param("max_work", DEFAULT_MAX_WORK, "compute budget per request: "
                               "largest K*H*N (object-steps) accepted; a request above it is "
                               "refused with the reason", bounds=(1, 100_000_000))
        self._slice_work = param("slice_work", 1500, "object-steps per compute slice; requests "
                                 "are computed one slice of each in turn, so a small request "
                                 "waits at most one slice per request ahead of it",
                                 bounds=(1, 100_000_000))
        max_pending = param("max_pending", 16, "most requests queued or computing at once; "
                            "more are refused as busy", bounds=(1, 1024))
        self._model = _create_model(self, backend, checkpoint, {
            "precision": precision, "num_threads": threads, "device": device})
        self._queue = FairWorkQueue(max_pending, on_done=self._wake, name="predict_push")
        self._service = self.create_service(PredictPush, "/sqpd/predict_push", self._on_predict,
                                            callback_group=ReentrantCallbackGroup())
        source = (f" from {checkpoint or 'the shipped checkpoint'} ({self._model.precision} on "
                  f"{self._model.device}, {torch_threads()} threads)" if is_learned(backend)
                  else "")
        self.get_logger().info(f"serving /sqpd/predict_push with backend '{backend}'{source}")

    async def _on_predict(self, request: PredictPush.Request,
                          response: PredictPush.Response) -> PredictPush.Response:
        try:
            arrays = superquadric_arrays(request.objects)
            parsed = parse_request(
                arrays["positions"], arrays["quaternions"], arrays["sizes"], arrays["e1"],
                arrays["e2"], request.action_frame, request.horizon,
                np.asarray(request.actions, dtype=np.float64), table_z=self._table_z,
                max_objects=self._max_objects, max_rows=self._max_rows, max_work=self._max_work,
            )
            job = self._queue.submit([partial(self._compute, part)
                                      for part in split_request(parsed, self._slice_work)])
        except (RequestError, QueueFullError) as err:
            response.success, response.message = False, str(err)
            self.get_logger().warn(f"rejected PredictPush: {err}")
            return response
        done = Future()
        job.add_done_callback(lambda _: done.set_result(None))  # on the worker thread
        await done
        try:
            parts = job.result()
        except Exception as err:  # a backend bug must not take the service down
            response.success, response.message = False, f"internal error: {err!r}"
            self.get_logger().error(f"PredictPush failed: {err!r}")
            return response
        poses = np.concatenate([p for p, _ in parts])
        k, h, n = poses.shape[:3]
        response.success, response.message = True, ""
        response.num_sequences, response.horizon, response.num_objects = k, h, n
        response.poses = flat_poses(poses).reshape(-1)
        response.compute_time_ms = sum(seconds for _, seconds in parts) * 1e3
        return response

    def _compute(self, part: PredictRequest) -> tuple[np.ndarray, float]:
        """One slice on the worker thread: its (k, H, N, 4, 4) poses and its compute time [s]."""
        t0 = time.perf_counter()
        poses = rollout(self._model, part)
        return poses, time.perf_counter() - t0

    def _wake(self) -> None:
        """A job finished (worker thread): wake the executor so that its waiting coroutine
        answers now rather than at the executor's next timeout."""
        executor = self.executor
        if executor is not None:
            executor.wake()

    def destroy_node(self) -> None:
        self._queue.close()
        super().destroy_node()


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
