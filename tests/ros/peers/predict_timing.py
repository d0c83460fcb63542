"""Times /sqpd/predict_push round trips from this process: the K=300, H=1, N=4 request of
``sqpd bench``, one warm-up call, then ``--calls`` timed ones. Prints one JSON line
``{"answered": .., "lost": .., "p50_ms": .., "p99_ms": ..}``. Used where the client must run
as its own process (another network namespace)."""

from __future__ import annotations

import argparse
import json
import time

from sqpd_interfaces.srv import PredictPush
from sqpd_ros.bench import _ClientNode, _percentiles, _scene
from sqpd_ros.client import ServiceTimeoutError


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--calls", type=int, default=30)
    p.add_argument("--wait", type=float, default=120.0, help="for the service to appear [s]")
    args = p.parse_args()
    objects, actions = _scene(4, 300, 1, seed=301)
    request = PredictPush.Request(objects=objects, action_frame=0, horizon=1, actions=actions)
    client = _ClientNode("sqpd_predict_timing")
    try:
        client.wait_ready(args.wait)
        client.call(request, timeout=60.0)
        times, lost = [], 0
        for _ in range(args.calls):
            t0 = time.perf_counter()
            try:
                client.call(request, timeout=30.0)
            except ServiceTimeoutError:
                lost += 1
                continue
            times.append(time.perf_counter() - t0)
        p50, p99 = _percentiles(times)
        print(json.dumps({"answered": len(times), "lost": lost, "p50_ms": p50, "p99_ms": p99}))
    finally:
        client.close()


if __name__ == "__main__":
    main()
