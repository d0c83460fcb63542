"""``sqpd eval perception``: the perception paths on fresh seeded scenes of the simulated cell.

Each scene: a seeded random drop of 1–4 library objects (:meth:`SimWorld.random_drop`, the data
generator's acceptance rules), one noisy wrist-camera capture at the capture pose (320×288,
organized, NaN for no return, ``depth_camera_link``), then for every path the same chain the
nodes run, timed per stage:

1. ``preprocess``: :func:`~sqpd_core.perception.pipeline.preprocess_scene` (camera → base frame,
   crop, RANSAC table, 2048 points), carrying the simulator's per-pixel labels along;
2. ``segmentation``: the path's segmenter on the 2048 points;
3. ``recognition``: the path's recogniser on the segments.

Each stage's wall-clock time (``latency_ms``) and this process's CPU time (``cpu_ms``, the
figure to read when other work shares the machine) are reported as medians over the scenes,
with the total's 90th percentile.

Scores against the simulator's ground truth come from :mod:`sqpd_core.perception.evaluation`;
the scene's random source is ``default_rng([seed, set code, scene])``, so a seed fixes every
scene and every path sees the same capture.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from sim_bridge.cell.world import SimWorld
    from sqpd_core.perception.evaluation import SceneScore, TrueObject
    from sqpd_core.perception.fitting import FittedSuperquadric
    from sqpd_core.perception.paths import PerceptionPath

PATH_NAMES = ("geometric", "learned")
STAGES = ("preprocess", "segmentation", "recognition")


def _object_range(text: str) -> tuple[int, int]:
    low, _, high = text.partition("-")
    try:
        lo, hi = int(low), int(high or low)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or N-M, got {text!r}") from None
    if not 1 <= lo <= hi <= 9:
        raise argparse.ArgumentTypeError(f"object counts must satisfy 1 <= N <= M <= 9, got "
                                         f"{text!r}")
    return lo, hi


def register(which: argparse._SubParsersAction) -> None:
    """Add ``perception`` to the targets of ``sqpd eval``."""
    p = which.add_parser(
        "perception", help="perception paths on fresh simulated scenes",
        description="Render fresh seeded scenes (1-4 objects) in the simulated cell and run "
                    "each perception path on the same capture: segmentation mIoU and object "
                    "count accuracy; recognition position, symmetry-aware orientation, size "
                    "and Chamfer errors against the true objects; latency per stage "
                    "(preprocess, segmentation, recognition) on this machine.")
    p.add_argument("--scenes", type=int, default=50, help="scenes (default 50)")
    p.add_argument("--seed", type=int, default=0, help="seed of the scenes (default 0)")
    p.add_argument("--set", dest="object_set", choices=["known", "unknown"], default="unknown",
                   help="object library (default unknown)")
    p.add_argument("--objects", type=_object_range, default=(1, 4),
                   help="objects per scene, N or N-M (default 1-4, cycled over the scenes)")
    p.add_argument("--paths", default=",".join(PATH_NAMES),
                   help=f"comma-separated perception paths (default {','.join(PATH_NAMES)})")
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads of the learned path (default: every usable CPU)")
    p.add_argument("--json", type=Path, help="write the figures here")
    p.add_argument("--plot-dir", type=Path,
                   help="write one PNG per scene here: cloud, labels, fits over true outlines")
    p.set_defaults(func=_run)


@dataclass
class _PathRun:
    """One path's per-scene scores and stage times [s]."""

    path: PerceptionPath
    scores: list[SceneScore]
    times: dict[str, list[float]]  # wall-clock seconds per stage
    cpu: dict[str, list[float]]  # this process's CPU seconds per stage


def _run(args: argparse.Namespace) -> int:
    import json

    from tqdm import tqdm

    from sim_bridge.cell.config import CameraConfig, CellConfig
    from sim_bridge.cell.world import SimWorld
    from sqpd_core.cell import CellGeometry
    from sqpd_core.perception.paths import perception_path
    from sqpd_core.provenance import run_record, write_json_atomic

    if args.scenes < 1:
        raise SystemExit("eval perception: --scenes must be >= 1")
    names = [n.strip() for n in args.paths.split(",") if n.strip()]
    unknown = sorted(set(names) - set(PATH_NAMES))
    if unknown or not names:
        raise SystemExit(f"eval perception: unknown path(s) {unknown}; choose from {PATH_NAMES}")
    table_z = CellGeometry().table_z
    runs = {name: _PathRun(perception_path(name, table_z=table_z, seed=args.seed,
                                           num_threads=args.threads), [],
                           {stage: [] for stage in STAGES}, {stage: [] for stage in STAGES})
            for name in names}
    counts = list(range(args.objects[0], args.objects[1] + 1))
    skipped = 0
    with SimWorld(CellConfig(), CameraConfig()) as world:
        for scene in tqdm(range(args.scenes), desc="scenes", unit="scene"):
            rng = np.random.default_rng([args.seed, ("known", "unknown").index(args.object_set),
                                         scene])
            if not world.random_drop(args.object_set, counts[scene % len(counts)], rng):
                skipped += 1
                continue
            capture = _capture(world, rng)
            for name, run in runs.items():
                result = _perceive(run, capture, np.random.default_rng([args.seed, scene]))
                if args.plot_dir is not None:
                    _plot_scene(args.plot_dir / f"scene_{scene:03d}_{name}.png", capture, result,
                                f"{args.object_set} scene {scene}, {name}")
    report: dict[str, Any] = {name: _summary(run) for name, run in runs.items()}
    report["scenes"] = args.scenes - skipped
    report["skipped_scenes"] = skipped
    report["object_set"] = args.object_set
    report["provenance"] = run_record(data={}, seed=args.seed)
    print(_table(report, names))
    if args.json:
        write_json_atomic(args.json, report)
        print(json.dumps({"json": str(args.json)}))
    return 0


@dataclass(frozen=True, eq=False)
class _Capture:
    """One scene as the camera and the simulator have it."""

    cloud: np.ndarray  # (H, W, 3) float32 [m], depth_camera_link, NaN = no return
    labels: np.ndarray  # (H, W) uint32 true labels per pixel (i + 1 = object i)
    camera_pose: np.ndarray  # (4, 4) float64, base frame
    truth: list[TrueObject]  # in world object order


def _capture(world: SimWorld, rng: np.random.Generator) -> _Capture:
    from sqpd_core.perception.evaluation import TrueObject

    frame = world.render_camera(world.wrist_camera_pose(), rng)
    truth = [TrueObject(spec.shape, pose, spec.half_extents, *spec.exponents)
             for spec, pose in zip(world.object_specs, world.object_poses(), strict=True)]
    return _Capture(frame.points, frame.labels, frame.camera_pose, truth)


@dataclass(frozen=True, eq=False)
class _Result:
    points: np.ndarray  # (2048, 3) float32 [m], base frame
    true_labels: np.ndarray  # (2048,) uint32
    labels: np.ndarray  # (2048,) uint32, predicted
    fits: list[FittedSuperquadric]


def _perceive(run: _PathRun, capture: _Capture, rng: np.random.Generator) -> _Result:
    """Run one path on one capture, append its stage times and score."""
    from sqpd_core.perception.evaluation import ScoreConfig, score_scene
    from sqpd_core.perception.pipeline import PipelineConfig, preprocess_scene

    path = run.path
    config = PipelineConfig()
    clocks = [(time.perf_counter(), time.process_time())]
    scene = preprocess_scene(capture.cloud, capture.camera_pose, config, rng,
                             labels=capture.labels)
    clocks.append((time.perf_counter(), time.process_time()))
    labels = (path.segment(scene.points, capture.camera_pose[:3, 3]) if scene.has_objects
              else np.zeros(0, dtype=np.uint32))
    clocks.append((time.perf_counter(), time.process_time()))
    fits = path.recognize(scene.points, labels, config.geometry.table_z, rng)
    clocks.append((time.perf_counter(), time.process_time()))
    for stage, (start, end) in zip(STAGES, zip(clocks, clocks[1:], strict=False), strict=True):
        run.times[stage].append(end[0] - start[0])
        run.cpu[stage].append(end[1] - start[1])
    true_labels = scene.labels if scene.labels is not None else np.zeros(0, np.uint32)
    run.scores.append(score_scene(true_labels, labels, fits, capture.truth, ScoreConfig(), rng))
    return _Result(scene.points, true_labels, labels, fits)


def _summary(run: _PathRun) -> dict[str, Any]:
    from sqpd_core.perception.evaluation import summarise

    summary: dict[str, Any] = summarise(run.scores)
    for key, clock in (("latency_ms", run.times), ("cpu_ms", run.cpu)):
        times = {stage: 1000 * np.asarray(t) for stage, t in clock.items()}
        total = sum(times.values())
        summary[key] = {stage: float(np.median(t)) for stage, t in times.items()}
        summary[key]["total"] = float(np.median(total))
        summary[key]["total_p90"] = float(np.percentile(total, 90))
    summary["path"] = run.path.description
    return summary


def _table(report: dict[str, Any], names: list[str]) -> str:
    rows = [
        "| path | mIoU | count acc | pos [cm] | rot sym [deg] | size [cm] | Chamfer [cm] | "
        "matched | preprocess [ms] | segmentation [ms] | recognition [ms] | total p50 [ms] | "
        "total CPU p50 [ms] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in names:
        s, r, t = (report[name][k] for k in ("segmentation", "recognition", "latency_ms"))
        rows.append(f"| {name} | {s['miou']:.3f} | {s['count_accuracy']:.2f} | "
                    f"{r['pos_err_cm']:.2f} | {r['rot_sym_err_deg']:.1f} | "
                    f"{r['size_err_cm']:.2f} | {r['chamfer_cm']:.2f} | "
                    f"{r['matched_fraction']:.2f} | {t['preprocess']:.0f} | "
                    f"{t['segmentation']:.0f} | {t['recognition']:.0f} | {t['total']:.0f} | "
                    f"{report[name]['cpu_ms']['total']:.0f} |")
    return "\n".join(rows)


def _plot_scene(path: Path, capture: _Capture, result: _Result, title: str) -> None:
    """Top view: true labels | predicted labels with the fitted footprints over the true ones."""
    import matplotlib

    from sqpd_core.perception.evaluation import sample_object_surface
    from sqpd_core.provenance import save_figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    fig, axes = plt.subplots(1, 2, figsize=(10, 5), sharex=True, sharey=True)
    for ax, labels, name in ((axes[0], result.true_labels, "true labels"),
                             (axes[1], result.labels, "predicted labels + fits")):
        if len(result.points):
            ax.scatter(result.points[:, 0], result.points[:, 1], c=labels % 10, cmap="tab10",
                       vmin=0, vmax=9, s=2)
        for obj in capture.truth:
            outline = sample_object_surface(obj, 400, rng)
            ax.scatter(outline[:, 0], outline[:, 1], s=0.3, c="0.6")
        ax.set_title(name)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    for fit in result.fits:
        corners = _footprint(fit)
        axes[1].plot(corners[:, 0], corners[:, 1], "r-", lw=1.2)
    fig.suptitle(title)
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _footprint(fit: FittedSuperquadric) -> np.ndarray:
    """(65, 2) float64 xy outline of a fitted upright superquadric's footprint [m]."""
    angle = np.linspace(0.0, 2 * np.pi, 65)
    c, s = np.cos(angle), np.sin(angle)
    power = fit.e2
    body = np.column_stack([fit.sizes[0] * np.sign(c) * np.abs(c) ** power,
                            fit.sizes[1] * np.sign(s) * np.abs(s) ** power])
    return np.asarray(body @ fit.pose[:2, :2].T + fit.pose[:2, 3], dtype=np.float64)
