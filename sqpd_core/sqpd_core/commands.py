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


def register_train(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd train dynamics``: train SQPD-Net or the MLP baseline on generated tuples."""
    p = subparsers.add_parser("train", help="train a network on generated data",
                              description="Train a network on generated push tuples.")
    which = p.add_subparsers(dest="network", metavar="NETWORK", required=True)
    d = which.add_parser(
        "dynamics", help="SQPD-Net (or the mlp baseline) dynamics model",
        description="Train the pushing dynamics model: best checkpoint on validation, last "
                    "checkpoint every epoch (re-run the same command to resume), loss curve.")
    d.add_argument("--train", type=Path, required=True, help="training split directory")
    d.add_argument("--val", type=Path, required=True, help="validation split directory")
    d.add_argument("--out", type=Path, required=True, help="run directory")
    d.add_argument("--model", choices=["sqpdnet", "mlp"], default="sqpdnet")
    d.add_argument("--epochs", type=int, default=60, help="total epochs (default 60)")
    d.add_argument("--batch-size", type=int, default=32, help="scenes per step (default 32)")
    d.add_argument("--lr", type=float, default=5e-4, help="Adam learning rate (default 5e-4)")
    d.add_argument("--noise-std", type=float, default=0.02,
                   help="multiplicative training noise sigma (default 0.02; 0 = off)")
    d.add_argument("--seed", type=int, default=1, help="seed (default 1)")
    d.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    d.add_argument("--fresh", action="store_true", help="ignore an existing last.pt")
    d.set_defaults(func=_run_train_dynamics)


def _run_train_dynamics(args: argparse.Namespace) -> int:
    import shlex
    import sys

    from sqpd_core.dynamics.training import TrainConfig, train

    config = TrainConfig(model=args.model, epochs=args.epochs, batch_size=args.batch_size,
                         lr=args.lr, noise_std=args.noise_std, seed=args.seed,
                         num_threads=args.threads)
    log = train(config, args.train, args.val, args.out, resume=not args.fresh,
                command="sqpd " + shlex.join(sys.argv[1:]))
    print(json.dumps({k: log[k] for k in ("best", "wall_time_s") if k in log}, indent=2))
    return 0


def register_eval(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd eval dynamics``: every model on the same tuples (ARCHITECTURE §7)."""
    p = subparsers.add_parser("eval", help="evaluate models on a test split",
                              description="Evaluate models on a test split.")
    which = p.add_subparsers(dest="target", metavar="TARGET", required=True)
    d = which.add_parser(
        "dynamics", help="dynamics models: sqpdnet, mlp, pybullet, static",
        description="Per-object position error |dxy_pred - dxy_gt| [cm] and wrapped orientation "
                    "error [deg], mean ± std, overall and by object count, for every model on "
                    "the same tuples; writes a PNG of representative predictions.")
    d.add_argument("--data", type=Path, required=True, help="test split directory")
    d.add_argument("--sqpdnet", type=Path, help="SQPD-Net checkpoint (best.pt)")
    d.add_argument("--mlp", type=Path, help="MLP baseline checkpoint")
    d.add_argument("--models", default="sqpdnet,mlp,pybullet,static",
                   help="comma-separated models to evaluate (default all four)")
    d.add_argument("--limit", type=int, help="only the first N tuples")
    d.add_argument("--json", type=Path, help="write the figures here")
    d.add_argument("--plot", type=Path, help="PNG of representative predictions")
    d.set_defaults(func=_run_eval_dynamics)


def _run_eval_dynamics(args: argparse.Namespace) -> int:
    from sqpd_core.data.dataset import load_tuple, tuple_paths
    from sqpd_core.dynamics.evaluation import evaluate_models, plot_predictions
    from sqpd_core.dynamics.registry import create_backend

    paths = tuple_paths(args.data)[: args.limit]
    if not paths:
        raise SystemExit(f"eval dynamics: no tuples in {args.data}")
    tuples = [load_tuple(p) for p in paths]
    table_z = float(tuples[0].table_z)
    models = {}
    for name in [m.strip() for m in args.models.split(",") if m.strip()]:
        checkpoint = getattr(args, name, None) if name in ("sqpdnet", "mlp") else None
        if name in ("sqpdnet", "mlp") and checkpoint is None:
            raise SystemExit(f"eval dynamics: --{name} CHECKPOINT is needed to evaluate {name}")
        options = {"checkpoint": checkpoint, "table_z": table_z} if checkpoint else {}
        models[name] = create_backend(name, **options)
    report = evaluate_models(models, tuples, progress=True)
    report["data"] = str(args.data)
    print(json.dumps(report, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))
    if args.plot:
        plot_predictions(models, tuples, args.plot, title=f"{args.data.name}")
    return 0
