"""sqpd_core's ``sqpd`` subcommands (entry points in the ``sqpd.commands`` group)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register_plot_dataset(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd plot-dataset``: motion distributions per object count + one labelled cloud."""
    p = subparsers.add_parser(
        "plot-dataset", help="plot a dataset's displacement/rotation distributions",
        description="Histogram of per-object planar displacements and rotations per object "
                    "count, and the labelled cloud of one tuple.")
    p.add_argument("--data", type=Path, required=True, help="split directory")
    p.add_argument("--out", type=Path, required=True, help="output directory for the PNGs")
    p.add_argument("--json", type=Path, help="write the summary figures here")
    p.set_defaults(func=_run_plot_dataset)


def _run_plot_dataset(args: argparse.Namespace) -> int:
    from sqpd_core.data.dataset import iter_split, load_tuple, tuple_paths
    from sqpd_core.data.plots import plot_labelled_cloud, plot_motion_distributions

    paths = tuple_paths(args.data)
    if not paths:
        raise SystemExit(f"plot-dataset: no tuples in {args.data}")
    args.out.mkdir(parents=True, exist_ok=True)
    summary = plot_motion_distributions(iter_split(args.data), args.out / "motions.png",
                                        f"{args.data.name}: {len(paths)} tuples")
    plot_labelled_cloud(load_tuple(paths[0]), args.out / "cloud.png", f"{paths[0].name}")
    report = {"data": str(args.data), "num_tuples": len(paths), "by_num_objects": summary}
    print(json.dumps(report, indent=2))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
    return 0
