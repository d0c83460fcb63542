"""dynamics_server under load, over real Fast DDS (issue 12, item 5).

* A request above the compute budget (the issue's K*H = 20000, N = 16, which took 47 s before
  the budget existed) is refused at once with a message naming the budget, and the server keeps
  serving.
* Beyond ``max_pending`` requests in flight, a request is refused as busy.
* Fairness: while a client sends requests at the compute budget back to back, another client's
  small requests wait at most about one compute slice, not a whole large request. The clients
  are separate processes (``sqpd_ros.bench.run_load``).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from sqpd_interfaces.srv import PredictPush
from sqpd_ros.bench import HEAVY_OBJECTS, LoadConfig, _scene, run_load
from sqpd_ros.dynamics_server import DEFAULT_MAX_WORK

pytestmark = pytest.mark.ros


def _request(k: int, n: int) -> PredictPush.Request:
    objects, actions = _scene(n, k, 1, seed=k)
    return PredictPush.Request(objects=objects, action_frame=0, horizon=1, actions=actions)


def _serve(launch, ros, *params: str):
    server = launch("dynamics_server", "--ros-args", *(a for p in params for a in ("-p", p)))
    client = ros.node.create_client(PredictPush, "/sqpd/predict_push")
    assert ros.spin_until(client.service_is_ready, 60.0), server.log()
    return server, client


def test_a_request_over_the_budget_is_refused_at_once_and_the_server_keeps_serving(
        launch, ros) -> None:
    server, client = _serve(launch, ros, "backend:=static")
    ros.call(client, _request(10, 4))  # warm-up: discovery of the response path
    t0 = time.perf_counter()
    response = ros.call(client, _request(20000, 16))
    answered_s = time.perf_counter() - t0
    assert not response.success
    assert (f"K*H*N = 20000*1*16 = 320000 object-steps exceed the compute budget max_work = "
            f"{DEFAULT_MAX_WORK}") in response.message
    assert answered_s < 5.0, answered_s  # generous (shared machine); it took 47 s before
    print(f"over-budget request refused in {1e3 * answered_s:.1f} ms")
    at_budget = ros.call(client, _request(DEFAULT_MAX_WORK // HEAVY_OBJECTS, HEAVY_OBJECTS))
    assert at_budget.success, at_budget.message
    assert len(at_budget.poses) == DEFAULT_MAX_WORK * 7
    assert server.alive() and "rejected PredictPush: K*H*N" in server.log()


def test_requests_beyond_max_pending_are_refused_as_busy(launch, ros) -> None:
    """max_pending = 1: of two large requests sent together one computes, the other is refused
    (a large request computes for about a second; the second arrives within milliseconds)."""
    _, client = _serve(launch, ros, "backend:=sqpdnet", "precision:=float32",
                       "num_threads:=1", "max_pending:=1")
    assert ros.call(client, _request(10, 4)).success  # warm-up
    heavy = _request(DEFAULT_MAX_WORK // HEAVY_OBJECTS, HEAVY_OBJECTS)
    futures = [client.call_async(heavy), client.call_async(heavy)]
    assert ros.spin_until(lambda: all(f.done() for f in futures), 120.0)
    outcomes = sorted((f.result().success, f.result().message) for f in futures)
    assert outcomes[1] == (True, "")
    assert not outcomes[0][0] and "busy" in outcomes[0][1] and "max_pending = 1" in outcomes[0][1]
    assert ros.call(client, _request(10, 4)).success  # and it serves again


def test_small_requests_are_not_stuck_behind_requests_at_the_budget(launch, ros) -> None:
    """Round robin over slices of slice_work = 1500 object-steps: a small request waits for about
    one slice of the large request, not for all 20 of them."""
    _serve(launch, ros, "backend:=sqpdnet", "precision:=float32", "num_threads:=1")
    load = run_load(LoadConfig(clients=1, duration=10.0, heavy=1, timeout=120.0,
                               resend_after=60.0))
    small, heavy = load, load["heavy"]
    print({"small": {k: small[k] for k in ("answered", "p50_ms", "p99_ms", "max_ms")},
           "heavy": {k: heavy[k] for k in ("answered", "p50_ms", "p99_ms", "max_ms")}})
    for group in (small, heavy):
        assert group["answered"] == group["sent"] >= 1 and group["lost"] == group["failed"] == 0
    assert small["answered"] > 3 * heavy["answered"]
    assert small["p99_ms"] < 0.5 * heavy["p50_ms"], (small, heavy)
    assert np.isfinite(small["p50_ms"])
