"""The ``sqpd`` subcommands that need ROS (entry points in the ``sqpd.commands`` group)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register_bench(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd bench``: /sqpd/predict_push round trip p50/p99 next to the in-process call."""
    p = subparsers.add_parser(
        "bench", help="latency of the dynamics prediction service",
        description="Start dynamics_server, time PredictPush round trips over Fast DDS for "
                    "K=300,H=1,N=4 and K=500,H=3,N=4, and the same requests in-process.")
    p.add_argument("--backend", default="sqpdnet", help="dynamics backend (default sqpdnet)")
    p.add_argument("--checkpoint", default="", help="checkpoint ('' = shipped)")
    p.add_argument("--precision", choices=["float32", "bfloat16"], default="float32")
    p.add_argument("--threads", type=int, default=1, help="torch threads in both (default 1)")
    p.add_argument("--calls", type=int, default=100, help="timed calls per case (default 100)")
    p.add_argument("--json", type=Path, help="write the figures here")
    p.set_defaults(func=_run_bench)


def _run_bench(args: argparse.Namespace) -> int:
    from sqpd_core.provenance import write_json_atomic
    from sqpd_ros.bench import BenchConfig, run_bench

    report = run_bench(BenchConfig(backend=args.backend, checkpoint=args.checkpoint,
                                   precision=args.precision, num_threads=args.threads,
                                   calls=args.calls))
    print(json.dumps(report, indent=2))
    if args.json:
        write_json_atomic(args.json, report)
    return 0
