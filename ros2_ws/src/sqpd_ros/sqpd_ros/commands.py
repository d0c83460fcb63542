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
    p.add_argument("--soak", type=float, default=0.0, metavar="MINUTES",
                   help="instead: repeat whole tasks through the node graph for MINUTES and "
                        "record every node's memory after each trial (growth from the first "
                        "trial, the warm-up, to the last); not a CI run")
    p.add_argument("--soak-task", default="singulation",
                   help="the task the soak repeats (default singulation)")
    p.add_argument("--plan", type=_count, default=0, metavar="SCENES",
                   help="instead: time SCENES MPC steps per task (sqpd task's seeded scenes, "
                        "K=300,H=1; grasping K=500,H=3 with grasp checks), broken down into "
                        "prediction, collision and grasp checks")
    p.add_argument("--plan-tasks", default="",
                   help="comma list of the tasks --plan times (default: all five)")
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


def _counts(text: str) -> tuple[int, ...]:
    """A comma list of integers >= 0, e.g. ``1,2,3`` (argparse type)."""
    return tuple(_count(part) for part in text.split(","))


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

    if args.soak:
        return _run_soak(args)
    if args.plan:
        return _run_plan(args)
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


def _run_plan(args: argparse.Namespace) -> int:
    from sqpd_core.provenance import write_json_atomic
    from sqpd_ros.plan_bench import PLAN_CASES, plan_table, run_plan_bench

    tasks = tuple(t for t in args.plan_tasks.split(",") if t) or tuple(PLAN_CASES)
    unknown = [t for t in tasks if t not in PLAN_CASES]
    if unknown:
        raise SystemExit(f"sqpd bench: --plan-tasks {','.join(unknown)} unknown; one of "
                         f"{', '.join(PLAN_CASES)}")
    report = run_plan_bench(args.plan, tasks=tasks, backend=args.backend)
    print(plan_table(report))
    if args.json:
        write_json_atomic(args.json, report)
    return 0


def _run_soak(args: argparse.Namespace) -> int:
    from sqpd_core.provenance import write_json_atomic
    from sqpd_ros.soak import run_soak
    from sqpd_ros.task_command import TASKS

    if args.soak < 0 or args.soak_task not in TASKS:
        raise SystemExit(f"sqpd bench: --soak needs MINUTES > 0 and --soak-task one of {TASKS}")
    report = run_soak(args.soak, task=args.soak_task, planner=args.backend)
    soak = report["soak"]
    print(f"soak: {soak['trials']} {soak['task']} trials in {soak['wall_s'] / 60:.1f} min, "
          f"{soak['successes']} successes")
    print("| node | RSS after warm-up [MiB] | at the end | growth | max |\n|---|---|---|---|---|")
    for node, m in soak["memory_mb"].items():
        print(f"| {node} | {m['after_warmup']:.0f} | {m['end']:.0f} | {m['growth']:+.1f} | "
              f"{m['max']:.0f} |")
    if args.json:
        write_json_atomic(args.json, report)
    return 0


def register_demo(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd demo [--task T] [--seed S] ...``: what ``make demo`` runs."""
    from sqpd_ros.task_command import PLANNERS, TASKS

    p = subparsers.add_parser(
        "demo", help="the whole cell on the simulated Franka runs one task, with a report",
        description="Bring up the whole node graph on the simulated cell (the single-process "
                    "cell executable, or each node as its own process with --processes), on "
                    "sim time, with a live 3D view in the browser; run one seeded task "
                    "closed-loop, print one line per MPC step, judge the result on the "
                    "simulator's ground truth and write a report to --out: a PNG per step, "
                    "summary.json and index.html. Exit status 0 on success, 3 when the task "
                    "failed, 1 on an error.")
    p.add_argument("--task", choices=TASKS, default="singulation",
                   help="the task (default singulation)")
    p.add_argument("--seed", type=int, default=0, help="scene and planner seed (default 0)")
    p.add_argument("--planner", choices=PLANNERS, default="sqpdnet",
                   help="dynamics backend of the MPC, or random (default sqpdnet)")
    p.add_argument("--object-set", choices=("known", "unknown"), default="known",
                   help="object library of the scene (default known)")
    p.add_argument("--num-objects", type=int, default=0,
                   help="objects in the scene, 1..4 (default: the task's, as sqpd task)")
    p.add_argument("--max-steps", type=int, default=10, help="pushes at most (default 10)")
    p.add_argument("--num-samples", type=int, default=100,
                   help="MPC sequences per step (default 100)")
    p.add_argument("--processes", action="store_true",
                   help="each node as its own process instead of the single-process cell")
    p.add_argument("--no-live-view", dest="live_view", action="store_false",
                   help="without live_view (the browser 3D view)")
    p.add_argument("--screenshot", action="store_true",
                   help="after the first push, headless chromium opens the live view and "
                        "saves <out>/live_view.png")
    p.add_argument("--web-port", type=int, default=9090,
                   help="live view's HTTP port (default 9090)")
    p.add_argument("--grpc-port", type=int, default=9876,
                   help="live view's recording stream port (default 9876)")
    p.add_argument("--out", type=Path, default=None,
                   help="report directory (default reports/demo/<task>_seed<S>)")
    p.set_defaults(func=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    from sqpd_ros.demo import DemoConfig, run_demo

    try:
        config = DemoConfig(task=args.task, seed=args.seed, planner=args.planner,
                            object_set=args.object_set, num_objects=args.num_objects,
                            max_steps=args.max_steps, num_samples=args.num_samples,
                            processes=args.processes, live_view=args.live_view,
                            screenshot=args.screenshot, web_port=args.web_port,
                            grpc_port=args.grpc_port,
                            out=args.out or Path("reports/demo") / f"{args.task}_seed{args.seed}")
        config.trial_config()
    except ValueError as err:
        raise SystemExit(f"sqpd demo: {err}") from None
    return run_demo(config)


def register_record(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd record --pushes N --out BAG``: random pushes through the graph, as rosbag2 MCAP.

    Options left out take :class:`sqpd_ros.record.RecordConfig`'s defaults (not imported here:
    ``sqpd --help`` stays fast)."""
    from sqpd_ros.task_command import RECORD_TASKS

    p = subparsers.add_parser(
        "record", help="record random pushes in the simulated cell as a rosbag2 (MCAP) bag",
        description="Start the node graph on the simulated cell (sim time, the random planner), "
                    "drop seeded scenes and run random pushes until --pushes were executed, "
                    "recording /points2, /depth/camera_info, /joint_states, /sqpd/objects, "
                    "/sqpd/executed_pushes and (evaluation only) the simulator's ground truth "
                    "to a rosbag2 bag in MCAP storage (ros2 bag info / Foxglove open it). "
                    "`sqpd dataset from-bag` labels it.")
    p.add_argument("--pushes", type=_count, required=True, help="executed pushes to record")
    p.add_argument("--out", type=Path, required=True, help="bag directory to create")
    p.add_argument("--domain", help="the cell's profile: train (default) or shifted (the "
                                    "held-out cell: other physics, push speed, depth noise)")
    p.add_argument("--seed", type=int, help="seed of the first scene (default 0)")
    p.add_argument("--num-objects", type=_counts,
                   help="objects per scene, or a comma list of counts taking turns (each for one "
                        "scene of every object set), e.g. 1,2,3,4 "
                        "(default 3)")
    p.add_argument("--task", choices=RECORD_TASKS,
                   help="the RunTask each scene runs its random pushes under (default "
                        "singulation; a 1-object scene needs moving)")
    p.add_argument("--pushes-per-scene", type=int, help="pushes before a new scene (default 5)")
    p.add_argument("--camera-rate", type=float, help="/points2 rate [Hz, sim time] (default 1; "
                                                     "the bag grows ~1.5 MB per cloud)")
    p.set_defaults(func=_run_record)


def _run_record(args: argparse.Namespace) -> int:
    import json

    from sqpd_ros.record import RecordConfig, record

    given = {k: getattr(args, k) for k in ("domain", "seed", "num_objects", "pushes_per_scene",
                                           "camera_rate", "task") if getattr(args, k) is not None}
    summary = record(RecordConfig(pushes=args.pushes, out=args.out, **given))
    print(json.dumps({k: summary[k] for k in ("out", "domain", "scenes", "messages")}))
    return 0
