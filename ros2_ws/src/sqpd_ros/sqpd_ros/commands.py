"""The ``sqpd`` subcommands that need ROS (entry points in the ``sqpd.commands`` group)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register_bench(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd bench``: /sqpd/predict_push round trip p50/p99 next to the in-process call."""
    p = subparsers.add_parser(
        "bench", help="latency of the dynamics prediction service, alone and under load",
        description="Start dynamics_server, time PredictPush round trips over Fast DDS for "
                    "K=300,H=1,N=4 and K=500,H=3,N=4, and the same requests in-process, for "
                    "each inference setting (default: the node's defaults, then float32 on 1 "
                    "thread). With --clients, then run that many concurrent clients of the "
                    "K=300,H=1,N=4 request against the first setting's server for --duration "
                    "seconds (--heavy adds clients sending requests at the server's compute "
                    "budget) and report sent / answered / failed / lost and p50 / p99.")
    p.add_argument("--backend", default="sqpdnet", help="dynamics backend (default sqpdnet)")
    p.add_argument("--checkpoint", default="", help="checkpoint ('' = shipped)")
    p.add_argument("--setting", action="append", type=_setting, dest="settings",
                   metavar="PRECISION:THREADS[:DEVICE]",
                   help="an inference setting of a learned backend, e.g. bfloat16:2 or "
                        "float32:1:cuda (threads 0 = every usable CPU); repeat for several "
                        "(default: auto:0:cpu and float32:1:cpu)")
    p.add_argument("--calls", type=_count, default=100,
                   help="timed calls per case (default 100; 0 = no latency cases)")
    p.add_argument("--clients", type=_count, default=0,
                   help="concurrent load clients (default 0 = no load run)")
    p.add_argument("--duration", type=float, default=60.0,
                   help="seconds every load client sends (default 60)")
    p.add_argument("--heavy", type=_count, default=0,
                   help="more load clients sending requests at the compute budget (default 0)")
    p.add_argument("--json", type=Path, help="write the figures here")
    p.set_defaults(func=_run_bench)


def _count(text: str) -> int:
    """An integer >= 0 (argparse type)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= 0")
    return value


def _setting(text: str):
    """``PRECISION:THREADS[:DEVICE]`` -> a BenchSettings (argparse type)."""
    from sqpd_core.dynamics.registry import DEVICES, PRECISIONS
    from sqpd_ros.bench import BenchSettings

    parts = text.split(":")
    try:
        precision, threads, device = (*parts, "cpu") if len(parts) == 2 else parts
        if precision not in PRECISIONS or device not in DEVICES or int(threads) < 0:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected PRECISION:THREADS[:DEVICE] with PRECISION in {PRECISIONS}, "
            f"THREADS >= 0 and DEVICE in {DEVICES}") from None
    return BenchSettings(precision, int(threads), device)


def _run_bench(args: argparse.Namespace) -> int:
    from sqpd_core.provenance import write_json_atomic
    from sqpd_ros.bench import DEFAULT_SETTINGS, BenchConfig, LoadConfig, report_table, run_bench

    if args.heavy and not args.clients:
        raise SystemExit("sqpd bench: --heavy needs --clients >= 1")
    if not (args.calls or args.clients):
        raise SystemExit("sqpd bench: nothing to measure (--calls 0 and no --clients)")
    load = (LoadConfig(clients=args.clients, duration=args.duration, heavy=args.heavy)
            if args.clients else None)
    report = run_bench(BenchConfig(backend=args.backend, checkpoint=args.checkpoint,
                                   settings=tuple(args.settings or DEFAULT_SETTINGS),
                                   calls=args.calls, load=load))
    print(report_table(report))
    if args.json:
        write_json_atomic(args.json, report)
    return 0
