"""sqpd_core's ``sqpd`` subcommands (entry points in the ``sqpd.commands`` group)."""

from __future__ import annotations

import argparse
import json
from importlib.metadata import entry_points
from pathlib import Path

EVAL_TARGETS_GROUP = "sqpd.eval_targets"  # entry points adding ``sqpd eval`` targets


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
    from sqpd_core.provenance import run_record, write_json_atomic

    paths = tuple_paths(args.data)
    if not paths:
        raise SystemExit(f"plot-dataset: no tuples in {args.data}")
    args.out.mkdir(parents=True, exist_ok=True)
    summary = plot_motion_distributions(iter_split(args.data), args.out / "motions.png",
                                        f"{args.data.name}: {len(paths)} tuples")
    plot_labelled_cloud(load_tuple(paths[0]), args.out / "cloud.png", f"{paths[0].name}")
    report = {"num_tuples": len(paths), "by_num_objects": summary,
              "provenance": run_record(data={"split": args.data}, seed=None)}
    print(json.dumps(report, indent=2))
    if args.json:
        write_json_atomic(args.json, report)
    return 0


def register_train(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd train dynamics``: train SQPD-Net or the MLP baseline on generated tuples."""
    from sqpd_core.dynamics.registry import LEARNED_BACKENDS
    from sqpd_core.dynamics.train_config import LR_SCHEDULES, ORIENTATION_LOSSES, TrainConfig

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
    default = TrainConfig()
    d.add_argument("--model", choices=LEARNED_BACKENDS, default=default.model)
    d.add_argument("--epochs", type=int, default=default.epochs,
                   help=f"total epochs (default {default.epochs})")
    d.add_argument("--batch-size", type=int, default=default.batch_size,
                   help=f"scenes per step (default {default.batch_size})")
    d.add_argument("--lr", type=float, default=default.lr,
                   help=f"Adam(W) peak learning rate (default {default.lr})")
    d.add_argument("--lr-schedule", choices=LR_SCHEDULES, default=default.lr_schedule,
                   help=f"learning-rate schedule over the epochs (default {default.lr_schedule})")
    d.add_argument("--weight-decay", type=float, default=default.weight_decay,
                   help=f"AdamW decoupled weight decay (default {default.weight_decay})")
    d.add_argument("--orientation-weight", type=float, default=default.orientation_weight,
                   help=f"weight w of the orientation term (default {default.orientation_weight})")
    d.add_argument("--orientation-loss", choices=ORIENTATION_LOSSES,
                   default=default.orientation_loss,
                   help=f"form of the orientation term (default {default.orientation_loss})")
    d.add_argument("--noise-std", type=float, default=default.noise_std,
                   help=f"multiplicative training noise sigma (default {default.noise_std}; "
                        "0 = off)")
    d.add_argument("--seed", type=int, default=default.seed,
                   help=f"seed (default {default.seed})")
    d.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    d.add_argument("--init", type=Path, default=None, metavar="CKPT",
                   help="fine-tune: start from this checkpoint's weights and normalisation "
                        "(e.g. the shipped sqpd_core/assets/sqpdnet_dynamics.pt) instead of a "
                        "fresh network")
    d.add_argument("--fresh", action="store_true", help="ignore an existing last.pt")
    d.set_defaults(func=_run_train_dynamics)
    _register_train_perception(which)


def _run_train_dynamics(args: argparse.Namespace) -> int:
    from sqpd_core.dynamics.train_config import TrainConfig
    from sqpd_core.dynamics.training import train

    config = TrainConfig(model=args.model, epochs=args.epochs, batch_size=args.batch_size,
                         lr=args.lr, lr_schedule=args.lr_schedule,
                         weight_decay=args.weight_decay,
                         orientation_weight=args.orientation_weight,
                         orientation_loss=args.orientation_loss, noise_std=args.noise_std,
                         seed=args.seed, num_threads=args.threads,
                         init_checkpoint=str(args.init or ""))
    log = train(config, args.train, args.val, args.out, resume=not args.fresh)
    print(json.dumps({k: log[k] for k in ("best", "wall_time_s") if k in log}, indent=2))
    return 0


def _register_train_perception(which: argparse._SubParsersAction) -> None:
    """``sqpd train segmentation`` / ``sqpd train recognition``: the learned perception nets."""
    from sqpd_core.perception.training_loop import LoopConfig

    default = LoopConfig()
    helps = {
        "segmentation": ("DGCNN instance segmentation (appendix C.1)",
                         "Train the DGCNN segmentation network (Hungarian-matched loss) on the "
                         "labelled clouds of push tuples, at reduced scale: a random subsample "
                         "of --points points per cloud, turned about z and jittered. Validation "
                         "(mIoU, count accuracy of the whole inference path) and last.pt every "
                         "--checkpoint-every steps; re-run the same command to resume; best.pt "
                         "is the best validation mIoU. Prints a JSON summary at the end."),
        "recognition": ("superquadric recognition network (appendix C.1)",
                        "Train the recognition network (scene points + segment flag -> "
                        "position, quaternion, half-extents, exponents; Gross-Boult loss on 512 "
                        "true surface points) on the true segments of push tuples. Validation "
                        "(position error [cm], Chamfer [cm] after the table post-processing) "
                        "and last.pt every --checkpoint-every steps; re-run to resume; best.pt "
                        "is the lowest validation position error. Prints a JSON summary."),
    }
    points = {"segmentation": 512, "recognition": 256}
    batch = {"segmentation": default.batch_size, "recognition": 16}
    for network, (short, description) in helps.items():
        t = which.add_parser(network, help=short, description=description)
        t.add_argument("--train", type=Path, required=True, help="training split directory")
        t.add_argument("--val", type=Path, required=True, help="validation split directory")
        t.add_argument("--out", type=Path, required=True, help="run directory")
        t.add_argument("--points", type=int, default=points[network],
                       help=f"points per network input (default {points[network]})")
        t.add_argument("--epochs", type=int, default=default.epochs,
                       help=f"passes over the training split (default {default.epochs})")
        t.add_argument("--max-steps", type=int, default=None,
                       help="end the schedule (the cosine runs over it) after this many steps "
                            "if fewer than --epochs give; may change on resume")
        t.add_argument("--batch-size", type=int, default=batch[network],
                       help=f"clouds (segmentation) or objects (recognition) per step "
                            f"(default {batch[network]})")
        t.add_argument("--lr", type=float, default=default.lr,
                       help=f"Adam peak learning rate, cosine to 0 (default {default.lr})")
        t.add_argument("--noise-std", type=float, default=0.001,
                       help="training jitter sigma [m] (default 0.001, appendix C.1)")
        t.add_argument("--val-limit", type=int, default=200,
                       help="validation tuples used, evenly spaced (default 200)")
        t.add_argument("--checkpoint-every", type=int, default=default.checkpoint_every,
                       help=f"steps between validations and checkpoints (default "
                            f"{default.checkpoint_every})")
        t.add_argument("--seed", type=int, default=default.seed,
                       help=f"seed (default {default.seed})")
        t.add_argument("--max-minutes", type=float, default=default.max_minutes,
                       help=f"wall-time budget of this invocation [min] (default "
                            f"{default.max_minutes:g})")
        t.add_argument("--threads", type=int, default=default.threads,
                       help=f"torch threads (default {default.threads})")
        t.add_argument("--fresh", action="store_true", help="ignore an existing last.pt")
        t.set_defaults(func=_run_train_perception)


def _run_train_perception(args: argparse.Namespace) -> int:
    from sqpd_core.perception.recognition_training import build_recognition_task
    from sqpd_core.perception.seg_training import build_segmentation_task
    from sqpd_core.perception.training_loop import LoopConfig, TrainingTask, train_task
    from sqpd_core.provenance import run_record

    config = LoopConfig(epochs=args.epochs, max_steps=args.max_steps,
                        batch_size=args.batch_size, lr=args.lr,
                        seed=args.seed, max_minutes=args.max_minutes,
                        checkpoint_every=args.checkpoint_every, threads=args.threads)
    build = (build_segmentation_task if args.network == "segmentation"
             else build_recognition_task)
    task: TrainingTask = build(args.train, args.val, points=args.points,
                               val_limit=args.val_limit, noise_std=args.noise_std,
                               seed=args.seed)
    provenance = run_record(data={"train": args.train, "val": args.val}, seed=args.seed)
    provenance |= task.counts()
    log = train_task(task, config, args.out, provenance, resume=not args.fresh)
    print(json.dumps({k: log[k] for k in ("best", "steps", "total_steps", "train_time_s",
                                          "wall_time_s")}, indent=2))
    return 0


def register_eval(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd eval dynamics``: every model on the same tuples (docs/ARCHITECTURE.md, Metrics)."""
    from sqpd_core.dynamics.registry import PRECISIONS

    p = subparsers.add_parser("eval", help="evaluate models on a test split",
                              description="Evaluate models on a test split.")
    which = p.add_subparsers(dest="target", metavar="TARGET", required=True)
    d = which.add_parser(
        "dynamics", help="dynamics models: sqpdnet, mlp, pybullet, static",
        description="Per-object position error |dxy_pred - dxy_gt| [cm], wrapped yaw error "
                    "[deg] and symmetry-aware orientation error [deg], mean ± std, overall, on "
                    "objects that moved and that did not, by object count and by shape class, "
                    "for every model on the same tuples. Prints a table; --json writes every "
                    "figure, --plot a PNG of representative predictions.")
    d.add_argument("--data", type=Path, required=True, help="test split directory")
    d.add_argument("--sqpdnet", type=Path, help="SQPD-Net checkpoint (default: the shipped one)")
    d.add_argument("--mlp", type=Path, help="MLP baseline checkpoint (default: the shipped one)")
    d.add_argument("--models", default="sqpdnet,mlp,pybullet,static",
                   help="comma-separated models to evaluate (default all four)")
    d.add_argument("--precision", choices=PRECISIONS, default="float32",
                   help="inference precision of the learned models (default float32, the "
                        "reference; 'auto' is what dynamics_server runs by default)")
    d.add_argument("--limit", type=int, help="only the first N tuples")
    d.add_argument("--shapes", choices=("true", "recognised"), default="true",
                   help="scene given to the models: the simulator's true shapes (default) or "
                        "the superquadrics perception recognises in each tuple's stored cloud "
                        "(the robot's view; errors on objects matched to a true one)")
    d.add_argument("--perception", default="geometric",
                   help="perception path of --shapes recognised (default geometric)")
    d.add_argument("--json", type=Path, help="write the figures here")
    d.add_argument("--plot", type=Path, help="PNG of representative predictions")
    d.set_defaults(func=_run_eval_dynamics)
    _register_eval_equivariance(which)
    _register_eval_finetune(which)
    # Targets that need another package (``sqpd eval perception`` renders sim scenes, so it
    # lives in sim_bridge) register themselves under this entry-point group.
    for entry in sorted(entry_points(group=EVAL_TARGETS_GROUP), key=lambda e: e.name):
        entry.load()(which)


def _run_eval_dynamics(args: argparse.Namespace) -> int:
    from sqpd_core.data.dataset import load_tuple, tuple_paths
    from sqpd_core.dynamics.checkpoints import shipped_checkpoint
    from sqpd_core.dynamics.evaluation import evaluate_models, report_table
    from sqpd_core.dynamics.plots import plot_predictions
    from sqpd_core.dynamics.registry import create_backend, is_learned
    from sqpd_core.provenance import run_record, write_json_atomic

    paths = tuple_paths(args.data)[: args.limit]
    if not paths:
        raise SystemExit(f"eval dynamics: no tuples in {args.data}")
    tuples = [load_tuple(p) for p in paths]
    names = [m.strip() for m in args.models.split(",") if m.strip()]
    checkpoints = {name: getattr(args, name) or shipped_checkpoint(name)
                   for name in names if is_learned(name)}
    models = {name: create_backend(name, **({"checkpoint": checkpoints[name],
                                            "precision": args.precision}
                                           if name in checkpoints else {}))
              for name in names}
    recognised = (None if args.shapes == "true"
                  else _recognised_scenes(tuples, args.perception))
    report = evaluate_models(models, tuples, progress=True, recognised=recognised)
    report["shapes"] = args.shapes
    if recognised is not None:
        report["perception"] = args.perception
        report["matched_fraction"] = (sum(len(r.matches) for r in recognised)
                                      / sum(t.num_objects for t in tuples))
    report["precision"] = {name: getattr(model, "precision", None)
                           for name, model in models.items()}
    report["provenance"] = run_record(data={"split": args.data}, seed=None,
                                      checkpoints=checkpoints)
    print(report_table(report))
    if args.json:
        write_json_atomic(args.json, report)
    if args.plot:
        plot_predictions(models, tuples, args.plot, title=f"{args.data.name}")
    return 0


def _recognised_scenes(tuples: list, path_name: str) -> list:
    """Each tuple's stored cloud through the perception path ``path_name``: the recognised
    scenes, matched to the true objects (:class:`~sqpd_core.dynamics.evaluation.RecognisedScene`).
    """
    import numpy as np
    from tqdm.auto import tqdm

    from sqpd_core.dynamics.evaluation import RecognisedScene
    from sqpd_core.dynamics.interface import ObjectSet
    from sqpd_core.perception.evaluation import ScoreConfig, TrueObject, match_fits
    from sqpd_core.perception.paths import capture_viewpoint, perception_path

    viewpoint = capture_viewpoint()
    scenes = []
    for index, t in enumerate(tqdm(tuples, desc=f"recognise ({path_name})", leave=False)):
        if not len(t.cloud):
            raise SystemExit("eval dynamics --shapes recognised: the tuples hold no clouds "
                             "(generated with --no-cloud)")
        path = perception_path(path_name, table_z=float(t.table_z))
        fits = path.recognize(t.cloud, path.segment(t.cloud, viewpoint), float(t.table_z),
                              np.random.default_rng(index))
        truth = [TrueObject(t.shape_class[i], t.poses_before[i], t.sizes[i], t.e1[i], t.e2[i])
                 for i in range(t.num_objects)]
        matches = np.array(match_fits(fits, truth, ScoreConfig().match_radius),
                           dtype=np.int64).reshape(-1, 2)
        objects = ObjectSet(np.array([f.pose for f in fits]).reshape(-1, 4, 4),
                            np.array([f.sizes for f in fits]).reshape(-1, 3),
                            np.array([f.e1 for f in fits]), np.array([f.e2 for f in fits]),
                            float(t.table_z))
        scenes.append(RecognisedScene(objects, matches))
    return scenes


def _register_eval_equivariance(which: argparse._SubParsersAction) -> None:
    """``sqpd eval equivariance``: numerical SE(2) check and the appendix D.2 study."""
    e = which.add_parser(
        "equivariance", help="SE(2) equivariance: numerical check + single-tuple study",
        description="Numerical check: max deviation of f(C scene, C push) from C f(scene, push) "
                    "over random planar C, on scenes of the split (the shipped SQPD-Net, "
                    "--checkpoint, or --untrained). Study (appendix D.2): SQPD-Net and the MLP "
                    "trained on one single-object tuple each, train error vs the error on "
                    "SE(2)-transformed copies, over several tuples.")
    e.add_argument("--data", type=Path, required=True, help="split directory of push tuples")
    e.add_argument("--json", type=Path, required=True, help="write the figures here")
    e.add_argument("--plot", type=Path, help="PNG of the study's train vs test errors")
    e.add_argument("--repeats", type=int, default=10, help="study tuples (default 10)")
    e.add_argument("--copies", type=int, default=9,
                   help="transformed test copies per study tuple (default 9)")
    e.add_argument("--transforms", type=int, default=1000,
                   help="random transforms per scene of the numerical check (default 1000)")
    e.add_argument("--scenes", type=int, default=8,
                   help="scenes of the numerical check (default 8)")
    e.add_argument("--checkpoint", type=Path,
                   help="SQPD-Net checkpoint of the numerical check (default: the shipped one)")
    e.add_argument("--untrained", action="store_true",
                   help="check a freshly initialised, seeded SQPD-Net instead of a checkpoint")
    e.add_argument("--steps", type=int, default=None,
                   help="Adam steps per single-tuple fit (default: the library's, 150)")
    e.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    e.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    e.set_defaults(func=_run_eval_equivariance)


def _run_eval_equivariance(args: argparse.Namespace) -> int:
    import time

    import numpy as np
    import torch

    from sqpd_core.data.dataset import load_tuple, tuple_paths
    from sqpd_core.dynamics.checkpoints import shipped_checkpoint
    from sqpd_core.dynamics.equivariance import (
        DEFAULT_STEPS,
        equivariance_study,
        numerical_equivariance,
    )
    from sqpd_core.dynamics.plots import plot_equivariance_study
    from sqpd_core.dynamics.sqpdnet import LearnedDynamics, PushDynamicsNet, build_net, load_model
    from sqpd_core.provenance import run_record, write_json_atomic

    started = time.perf_counter()
    torch.set_num_threads(args.threads)
    paths = tuple_paths(args.data)
    if not paths:
        raise SystemExit(f"eval equivariance: no tuples in {args.data}")
    tuples = [load_tuple(p) for p in paths]
    rng = np.random.default_rng(args.seed)
    picked = rng.choice(len(tuples), size=min(args.scenes, len(tuples)), replace=False)
    scenes = [tuples[i] for i in sorted(picked)]
    checkpoint = None if args.untrained else args.checkpoint or shipped_checkpoint("sqpdnet")
    model: PushDynamicsNet | LearnedDynamics
    if checkpoint is None:
        with torch.random.fork_rng():
            torch.manual_seed(args.seed)
            model = build_net("sqpdnet")
    else:
        model = load_model(checkpoint, expected_kind="sqpdnet")
    numerical = numerical_equivariance(model, scenes, args.transforms, rng=rng)
    numerical["checkpoint"] = str(checkpoint) if checkpoint else "untrained (seeded)"
    steps = DEFAULT_STEPS if args.steps is None else args.steps
    study = equivariance_study(tuples, repeats=args.repeats, copies=args.copies, steps=steps,
                               seed=args.seed, rng=rng)
    report = {"numerical": numerical, "study": study,
              "wall_time_s": time.perf_counter() - started,
              "provenance": run_record(data={"split": args.data}, seed=args.seed,
                                       checkpoints={"sqpdnet": checkpoint} if checkpoint else {})}
    summary = {k: {f: v[f] for f in ("train_position_cm", "test_position_cm", "test_train_ratio",
                                     "train_orientation_deg", "test_orientation_deg")}
               for k, v in study.items()}
    print(json.dumps({"numerical": numerical, "study": summary,
                      "wall_time_s": report["wall_time_s"]}, indent=2))
    write_json_atomic(args.json, report)
    if args.plot:
        plot_equivariance_study(study, args.plot, title=f"equivariance study, {args.data.name}: "
                                f"{args.repeats} tuples x {args.copies} copies")
    return 0


def _register_eval_finetune(which: argparse._SubParsersAction) -> None:
    """``sqpd eval finetune``: the adaptation study (sqpd_core.dynamics.finetune)."""
    from sqpd_core.dynamics.finetune import FinetuneConfig

    default = FinetuneConfig()
    e = which.add_parser(
        "finetune", help="fine-tuning on recorded pushes vs scratch vs the unadapted model",
        description="Split the recorded tuples (sqpd dataset from-bag) in recording order into "
                    "a training pool and a validation split, fine-tune the shipped SQPD-Net and "
                    "train a fresh one on the first N pool tuples for each --pushes N, and "
                    "score them, the unadapted model and the baselines on the held-out tuples "
                    "of the same cell (sqpd generate --domain shifted). Runs resume.")
    e.add_argument("--recorded", type=Path, required=True, help="tuples labelled from a bag")
    e.add_argument("--test", type=Path, required=True, help="held-out tuples with ground truth")
    e.add_argument("--out", type=Path, required=True, help="run directory (splits, checkpoints)")
    e.add_argument("--pushes", default=",".join(map(str, default.pushes)),
                   help=f"training sizes (default {','.join(map(str, default.pushes))})")
    e.add_argument("--finetune-epochs", type=int, default=default.finetune_epochs)
    e.add_argument("--finetune-lr", type=float, default=default.finetune_lr)
    e.add_argument("--scratch-epochs", type=int, default=default.scratch_epochs)
    e.add_argument("--seed", type=int, default=default.seed)
    e.add_argument("--bag", type=Path, help="the recording: adds the labels' error against its "
                                            "ground truth (a simulated recording)")
    e.add_argument("--json", type=Path, required=True, help="write the figures here")
    e.add_argument("--plot", type=Path, help="PNG of the learning curve")
    e.add_argument("--ship", type=Path, help="copy the fine-tuned checkpoint of the largest "
                                             "size here (the JSON's \"checkpoint\")")
    e.set_defaults(func=_run_eval_finetune)


def _run_eval_finetune(args: argparse.Namespace) -> int:
    from sqpd_core.dynamics.finetune import FinetuneConfig, run_study
    from sqpd_core.dynamics.plots import plot_finetune_curve
    from sqpd_core.provenance import run_record, write_json_atomic

    config = FinetuneConfig(pushes=tuple(int(n) for n in args.pushes.split(",")),
                            finetune_epochs=args.finetune_epochs, finetune_lr=args.finetune_lr,
                            scratch_epochs=args.scratch_epochs, seed=args.seed)
    result = run_study(args.recorded, args.test, args.out, config)
    if args.bag:
        from sqpd_core.data.bag_dataset import label_error_report

        result["label_error"] = label_error_report(args.bag, args.recorded)
    if args.ship:
        import shutil

        from sqpd_core.provenance import atomic_output

        with atomic_output(args.ship) as tmp:
            shutil.copyfile(result["finetuned"]["checkpoints"][-1], tmp)
        result["checkpoint"] = str(args.ship)
    result["provenance"] = run_record(data={"recorded": args.recorded, "test": args.test},
                                      seed=args.seed)
    write_json_atomic(args.json, result)
    if args.plot:
        plot_finetune_curve(result, args.plot)
    print(json.dumps({k: result[k] for k in ("pushes", "base", "finetuned", "scratch")},
                     indent=1))
    return 0


def register_dataset(subparsers: argparse._SubParsersAction) -> None:
    """``sqpd dataset from-bag`` / ``label-error`` / ``truth-tuples`` / ``truth-pushes``: push
    tuples from a recording of the cell."""
    p = subparsers.add_parser("dataset", help="push tuples from a rosbag2 recording",
                              description="Turn a recording of the cell into push tuples.")
    which = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    f = which.add_parser(
        "from-bag", help="cut a bag into push tuples, labelled by registration",
        description="Cut a rosbag2 recording (sqpd record, or ros2 bag record of /points2, "
                    "/joint_states, /sqpd/objects and /sqpd/executed_pushes on the real cell) "
                    "into one push tuple per successful push: the recognised objects before, "
                    "the push, and each object's pose after it estimated by ICP of the after "
                    "cloud to the object's superquadric. Never reads the /sim ground truth. "
                    "Writes the tuples and from_bag.json (counts, skip reasons, fits).")
    f.add_argument("bag", type=Path, help="bag directory")
    f.add_argument("--out", type=Path, required=True, help="split directory to write")
    f.add_argument("--arm-id", default="panda", choices=("panda", "fr3"))
    f.add_argument("--hand-to-camera", type=float, nargs=7, metavar=("X", "Y", "Z", "QX", "QY",
                                                                    "QZ", "QW"),
                   help="wrist camera mount (the hand-eye calibration); default: the sim's")
    f.add_argument("--settle-time", type=float, default=0.0,
                   help="the after cloud is taken at least this long after a push [s]")
    f.add_argument("--seed", type=int, default=0)
    f.set_defaults(func=_run_from_bag)
    e = which.add_parser(
        "label-error", help="labels of a simulated recording against its ground truth",
        description="Position [cm] and symmetry-aware orientation [deg] errors of the labels "
                    "from-bag wrote, against the simulator's ground truth in the bag, beside "
                    "those of no-motion labels.")
    e.add_argument("bag", type=Path, help="bag directory")
    e.add_argument("--data", type=Path, required=True, help="what from-bag wrote")
    e.add_argument("--json", type=Path, help="write the figures here")
    e.set_defaults(func=_run_label_error)
    t = which.add_parser(
        "truth-tuples", help="diagnosis: a simulated recording's tuples with its ground truth",
        description="Rewrite the tuples from-bag wrote with the simulator's ground truth in the "
                    "bag, to tell how much of a fine-tuning result is the labels' doing: "
                    "--replace labels keeps the recognised objects and replaces each label by "
                    "the true motion; --replace all writes the true shapes and poses (the tuple "
                    "sqpd generate would have written for the push). A diagnosis only: the "
                    "recorded-data loop itself never reads ground truth.")
    t.add_argument("bag", type=Path, help="bag directory (a simulated recording)")
    t.add_argument("--data", type=Path, required=True, help="what from-bag wrote")
    t.add_argument("--out", type=Path, required=True, help="split directory to write")
    t.add_argument("--replace", choices=("labels", "all"), required=True,
                   help="what the truth replaces")
    t.set_defaults(func=_run_truth_tuples)
    h = which.add_parser(
        "truth-pushes", help="held-out set: every cut push of a simulated recording, true",
        description="Write one tuple per push of a simulated recording that from-bag can cut "
                    "(successful, objects recognised before, a cloud after), labelled or not, "
                    "with the simulator's true shapes and poses: a held-out test set of the "
                    "pushes the running cell makes (sqpd eval finetune --test). Pushes that "
                    "toppled an object are left out. Writes the tuples and truth_pushes.json.")
    h.add_argument("bag", type=Path, help="bag directory (a simulated recording)")
    h.add_argument("--out", type=Path, required=True, help="split directory to write")
    h.add_argument("--settle-time", type=float, default=0.0,
                   help="the after pose is taken at least this long after a push [s]")
    h.set_defaults(func=_run_truth_pushes)


def _run_from_bag(args: argparse.Namespace) -> int:
    from sqpd_core.data.bag_dataset import BagConfig, bag_to_tuples
    from sqpd_core.geometry import pose_from_pos_quat

    options: dict = {"arm_id": args.arm_id, "settle_time": args.settle_time, "seed": args.seed}
    if args.hand_to_camera:
        pose = pose_from_pos_quat(args.hand_to_camera[:3], args.hand_to_camera[3:])
        options["hand_to_camera"] = tuple(map(tuple, pose.tolist()))
    if not args.bag.is_dir():
        raise SystemExit(f"dataset from-bag: {args.bag} is not a bag directory")
    try:
        report = bag_to_tuples(args.bag, args.out, BagConfig(**options))
    except ValueError as error:
        raise SystemExit(f"dataset from-bag: {error}") from None
    print(json.dumps({k: report[k] for k in ("bag", "out", "pushes", "tuples", "skipped")}))
    return 0


def _run_truth_tuples(args: argparse.Namespace) -> int:
    from sqpd_core.data.bag_dataset import truth_tuples

    try:
        written, left_out = truth_tuples(args.bag, args.data, args.out, args.replace)
    except ValueError as error:
        raise SystemExit(f"dataset truth-tuples: {error}") from None
    print(json.dumps({"out": str(args.out), "tuples": written, "left_out": left_out,
                      "replace": args.replace}))
    return 0


def _run_truth_pushes(args: argparse.Namespace) -> int:
    from sqpd_core.data.bag_dataset import BagConfig, truth_pushes

    if not args.bag.is_dir():
        raise SystemExit(f"dataset truth-pushes: {args.bag} is not a bag directory")
    try:
        report = truth_pushes(args.bag, args.out, BagConfig(settle_time=args.settle_time))
    except ValueError as error:
        raise SystemExit(f"dataset truth-pushes: {error}") from None
    print(json.dumps({k: report[k] for k in ("bag", "out", "pushes", "tuples", "skipped")}))
    return 0


def _run_label_error(args: argparse.Namespace) -> int:
    from sqpd_core.data.bag_dataset import label_error_report
    from sqpd_core.provenance import write_json_atomic

    report = label_error_report(args.bag, args.data)
    print(json.dumps(report, indent=1))
    if args.json:
        write_json_atomic(args.json, report)
    return 0
