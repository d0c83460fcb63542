"""``sqpd task``: closed-loop trials of a manipulation task through the node graph (the
``sqpd.commands`` entry point; the work is in :mod:`sqpd_ros.task_trials`)."""

from __future__ import annotations

import argparse
from pathlib import Path

#: The task names of RunTask.task (owned here, in a module ``sqpd --help`` imports cheaply).
TASKS = ("moving", "singulation", "grasping_clutter", "grasping_large", "interactive_moving")
#: Planners of ``sqpd task``: a dynamics backend of the MPC, or ``random`` (no dynamics).
PLANNERS = ("sqpdnet", "mlp", "pybullet", "random")
#: The tasks ``sqpd record`` can run its random pushes under.
RECORD_TASKS = ("singulation", "moving")


def register_task(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd task TASK --trials N --seed S --planner P --json PATH``."""
    p = subparsers.add_parser(
        "task", help="closed-loop task trials through the node graph",
        description="Start the node graph (sim_bridge on sim time, perception, dynamics_server "
                    "with the planner's backend, push_executor, mpc_planner) as processes "
                    "logging to --run-dir, reset a seeded scene per trial, run the task "
                    "closed-loop and judge it on the simulator's ground truth (fall-off and "
                    "the step limit are failures). Prints a summary, writes the figures to "
                    "--json.")
    p.add_argument("task", choices=TASKS, help="the task")
    p.add_argument("--trials", type=int, default=20, help="trials (default 20)")
    p.add_argument("--seed", type=int, default=0, help="scene seed of trial 0; trial i uses "
                   "seed + i (default 0); also the planner's seed")
    p.add_argument("--planner", choices=PLANNERS, default="sqpdnet",
                   help="dynamics backend of the MPC, or random (a uniformly drawn "
                        "collision-free push); default sqpdnet")
    p.add_argument("--num-objects", type=int, default=0,
                   help="objects per scene, 1..4 (default: 3, grasping_clutter 4)")
    p.add_argument("--max-steps", type=int, default=10, help="pushes per trial (default 10)")
    p.add_argument("--num-samples", type=int, default=100,
                   help="MPC sequences per step (default 100)")
    p.add_argument("--horizon", type=int, default=0,
                   help="pushes per MPC sequence (default 0: the task's, 1 or 3 for grasping)")
    p.add_argument("--object-sets", default="known,unknown",
                   help="object libraries, trial i takes set i mod their number "
                        "(default known,unknown)")
    p.add_argument("--real-time-factor", type=float, default=0.0,
                   help="sim_bridge's target sim s per wall s; 0 = as fast as it can "
                        "(default 0)")
    p.add_argument("--camera-rate", type=float, default=2.0,
                   help="sim_bridge's /points2 rate [Hz of sim time] (default 2; the node's is 5: "
                        "fewer renders leave more CPU to the rest)")
    p.add_argument("--dynamics-threads", type=int, default=1,
                   help="torch threads of dynamics_server (default 1)")
    p.add_argument("--domain", default="train",
                   help="the simulated cell's profile: train (the data-generation cell, "
                        "default) or shifted (other physics, push speed and depth noise)")
    p.add_argument("--run-dir", type=Path, default=None,
                   help="node logs (default logs/task/<task>_<planner>_seed<S>)")
    p.add_argument("--json", type=Path, help="write the figures here")
    p.set_defaults(func=_run_task)


def _run_task(args: argparse.Namespace) -> int:
    from sqpd_core.provenance import write_json_atomic
    from sqpd_ros.task_trials import TrialConfig, run_trials

    run_dir = args.run_dir or Path("logs/task") / f"{args.task}_{args.planner}_seed{args.seed}"
    config = TrialConfig(task=args.task, trials=args.trials, seed=args.seed,
                         planner=args.planner, num_objects=args.num_objects,
                         max_steps=args.max_steps, num_samples=args.num_samples,
                         horizon=args.horizon,
                         object_sets=tuple(args.object_sets.split(",")),
                         real_time_factor=args.real_time_factor, camera_rate=args.camera_rate,
                         dynamics_threads=args.dynamics_threads, run_dir=run_dir,
                         domain=args.domain)
    report = run_trials(config)
    print(f"{report['task']} / {report['planner']}: {report['successes']}/{report['trials']} "
          f"succeeded ({100 * report['success_rate']:.0f} %), mean steps "
          f"{report['mean_steps']:.1f}, plan p50 {_rounded(report['plan_time_ms_p50'], 0)} ms, "
          f"failures {report['failures']}, real-time factor p50 "
          f"{_rounded(report['real_time_factor']['p50'], 2)}")
    if args.json:
        write_json_atomic(args.json, report)
    return 0


def _rounded(value: float | None, digits: int) -> str:
    """``value`` with ``digits`` decimals, or ``n/a`` (a run without pushes has no times)."""
    return "n/a" if value is None else f"{value:.{digits}f}"
