"""sim_bridge's ``sqpd`` subcommands (registered under the ``sqpd.commands`` entry points)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _object_range(text: str) -> tuple[int, int]:
    low, _, high = text.partition("-")
    try:
        return int(low), int(high or low)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or N-M, got {text!r}") from None


def register_generate(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd generate``: simulated push tuples (appendix D.1), seeded, parallel, resumable."""
    from sim_bridge.cell.domains import DOMAINS  # no pybullet: fine for --help

    p = subparsers.add_parser(
        "generate", help="generate push tuples in the simulated cell",
        description="Generate push tuples in the PyBullet cell (appendix D.1). Re-running with "
                    "the same arguments resumes an interrupted run; output is byte-identical "
                    "for a seed, whatever the number of workers.")
    p.add_argument("--out", type=Path, required=True, help="dataset directory (one split)")
    p.add_argument("--tuples", type=int, required=True, help="number of tuples to write")
    p.add_argument("--objects", type=_object_range, default=(1, 4),
                   help="objects per scene, N or N-M (default 1-4; tuples split evenly)")
    p.add_argument("--set", dest="object_set", choices=["known", "unknown"], default="known",
                   help="object library (default known)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--workers", type=int, default=1, help="parallel simulator processes")
    p.add_argument("--pushes", type=int, default=20, help="most pushes per sequence (default 20)")
    p.add_argument("--no-cloud", action="store_true", help="do not store the labelled cloud")
    p.add_argument("--domain", choices=list(DOMAINS), default="train",
                   help="cell profile (physics, camera, push speed): train = the cell the "
                        "shipped models were trained on (default); shifted = the held-out "
                        "'other cell' (other frictions, masses, centres of mass, push speed, "
                        "depth noise) for fine-tuning evaluation")
    p.add_argument("--json", type=Path, help="write the run's figures (tuples/s, ...) here")
    p.set_defaults(func=_run_generate)


def _run_generate(args: argparse.Namespace) -> int:
    from sim_bridge.datagen.generate import (  # imports pybullet: not for --help
        GenerateConfig,
        generate,
    )

    config = GenerateConfig(tuples=args.tuples, min_objects=args.objects[0],
                            max_objects=args.objects[1], object_set=args.object_set,
                            seed=args.seed, pushes=args.pushes, store_cloud=not args.no_cloud,
                            domain=args.domain)
    report = generate(args.out, config, workers=args.workers)
    rate = report.written / report.wall_time if report.wall_time > 0 else 0.0
    from sqpd_core.provenance import run_record, write_json_atomic

    figures = {"out": str(args.out), "workers": args.workers, "written": report.written,
               "total": report.total, "sequences": report.sequences,
               "wall_time_s": round(report.wall_time, 2), "tuples_per_s": round(rate, 3),
               "provenance": run_record(data={"out": args.out}, seed=args.seed)}
    print(json.dumps(figures))
    if args.json:
        write_json_atomic(args.json, figures)
    return 0


def register_plot_scene(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd plot-scene``: one rendered wrist-camera capture with its labelled cloud."""
    p = subparsers.add_parser(
        "plot-scene", help="render a random scene: depth, labels and the labelled cloud",
        description="Drop a random scene (as sqpd generate does), capture it from the wrist "
                    "camera at the capture pose and plot depth, labels and the 2048-point cloud.")
    p.add_argument("--out", type=Path, required=True, help="output PNG")
    p.add_argument("--objects", type=int, default=4, help="objects in the scene (default 4)")
    p.add_argument("--set", dest="object_set", choices=["known", "unknown"], default="known")
    p.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    p.set_defaults(func=_run_plot_scene)


def _run_plot_scene(args: argparse.Namespace) -> int:
    import numpy as np

    from sim_bridge.cell.config import CameraConfig, CellConfig
    from sim_bridge.cell.world import SimWorld
    from sim_bridge.datagen.plots import plot_capture

    rng = np.random.default_rng(args.seed)
    with SimWorld(CellConfig(), CameraConfig()) as world:
        if not world.random_drop(args.object_set, args.objects, rng):
            raise SystemExit(f"plot-scene: no acceptable scene for seed {args.seed}")
        frame = world.render_camera(world.wrist_camera_pose(), rng)
        plot_capture(frame, world.config, args.out, rng,
                     f"{args.objects} {args.object_set} objects, seed {args.seed}")
    print(f"wrote {args.out}")
    return 0
