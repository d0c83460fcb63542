"""Figures of the dynamics models: loss curves, prediction strips, the equivariance study.

Every figure is drawn on its own Agg canvas (no pyplot state) and written as a PNG; parent
directories are created.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon
from numpy.typing import NDArray
from scipy.spatial import ConvexHull

from sqpd_core.data.dataset import PushTuple
from sqpd_core.data.objects import ShapeClass
from sqpd_core.dynamics.interface import DynamicsModel, ObjectSet, PushBatch
from sqpd_core.provenance import save_figure

__all__ = ["footprint", "plot_equivariance_study", "plot_finetune_curve", "plot_loss_curves",
           "plot_predictions"]

#: Drawing styles of the prediction strip: before (filled grey), ground truth after (black),
#: the push (red arrow) and one (colour, dash) per model, none of them grey, black or red.
_BEFORE: dict[str, Any] = {"facecolor": "0.82", "edgecolor": "0.55", "linewidth": 1.0}
_GROUND_TRUTH: dict[str, Any] = {"fill": False, "edgecolor": "black", "linewidth": 2.2}
_PUSH_COLOUR = "tab:red"
_MODEL_STYLES = (("tab:blue", (0, (5, 2))), ("tab:orange", (0, (6, 2, 1, 2))),
                 ("tab:green", (0, (1, 1.5))), ("tab:purple", (0, (3, 1, 1, 1, 1, 1))),
                 ("tab:cyan", (0, (8, 3))))
_RIM_SAMPLES = 72  # points per end circle of a cylinder footprint


def _new_figure(width: float, height: float, dpi: int = 110) -> Figure:
    figure = Figure(figsize=(width, height), dpi=dpi, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _save(figure: Figure, path: Path) -> Path:
    return save_figure(figure, path)


def plot_loss_curves(
    path: Path, history: Sequence[Mapping[str, Any]], title: str, *,
    orientation_weight: float, orientation_loss: str = "cosine",
) -> Path:
    """Train and validation losses per epoch (log scale): total, position, orientation terms.

    Args:
        path: the PNG to write.
        history: one entry per epoch with ``epoch``, ``train_loss``, ``val_loss``,
            ``train_position``, ``val_position`` (mean squared position error [m^2]) and
            ``train_orientation``, ``val_orientation`` (mean orientation term, unitless), as
            in a training log.
        title: figure title.
        orientation_weight, orientation_loss: the loss's w and form (for the labels).

    Returns:
        ``path``.
    """
    form = "(1 − cos Δθ error)" if orientation_loss == "cosine" else "(1 − cos Δθ error)²"
    panels: tuple[tuple[str, Callable[[NDArray[np.float64]], NDArray[np.float64]], str, str,
                        str], ...] = (
        ("loss", np.asarray, "total loss (position m², orientation unitless)",
         f"total: |Δxy error|² + {orientation_weight:g} · {form}", "log"),
        ("position", lambda m2: 100.0 * np.sqrt(m2), "RMS position error [cm]",
         "position term, as √(mean |Δxy error|²)", "linear"),
        ("orientation", np.asarray, "orientation term [unitless]", f"orientation: mean {form}",
         "log"),
    )
    figure = _new_figure(13.5, 4.2)
    epochs = [h["epoch"] for h in history]
    for column, (key, convert, ylabel, panel_title, scale) in enumerate(panels):
        ax = figure.add_subplot(1, 3, column + 1)
        for split, label in (("train", "train"), ("val", "validation")):
            values = np.array([h[f"{split}_{key}"] for h in history], dtype=np.float64)
            ax.plot(epochs, convert(values), marker="." if len(epochs) < 30 else None,
                    label=label)
        ax.set(xlabel="epoch [passes over the training split]", ylabel=ylabel, yscale=scale,
               title=panel_title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    figure.suptitle(title)
    return _save(figure, path)


def footprint(pose: NDArray[np.float64], size: NDArray[np.float64],
              shape_class: int) -> NDArray[np.float64]:
    """Top-view outline of a box or cylinder (its silhouette on the table plane).

    Args:
        pose: (4, 4) float64 object pose, base frame.
        size: (3,) float64 half-extents a1 a2 a3 [m] along the body axes (a cylinder's axis is
            body z, its radius a1 = a2).
        shape_class: :class:`~sqpd_core.data.objects.ShapeClass` value.

    Returns:
        (P, 2) float64 convex polygon, x y [m] in the base frame, counter-clockwise: a rectangle
        for an upright box, a circle for an upright cylinder, the exact silhouette otherwise.
    """
    if shape_class == ShapeClass.CYLINDER:
        angle = np.linspace(0.0, 2.0 * np.pi, _RIM_SAMPLES, endpoint=False)
        rim = np.column_stack([np.cos(angle), np.sin(angle)])
        body = np.concatenate([np.column_stack([rim, np.full(len(rim), z)]) for z in (-1, 1)])
    else:
        body = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                        dtype=np.float64)
    world = (body * size) @ pose[:3, :3].T + pose[:3, 3]
    hull = ConvexHull(world[:, :2])
    return np.asarray(world[hull.vertices, :2], dtype=np.float64)


def _spread_over_counts(tuples: Sequence[PushTuple], count: int) -> list[PushTuple]:
    """Up to ``count`` tuples, taking the middle remaining one of each object count in turn."""
    by_count: dict[int, list[PushTuple]] = {}
    for t in tuples:
        by_count.setdefault(t.num_objects, []).append(t)
    chosen: list[PushTuple] = []
    while len(chosen) < count and any(by_count.values()):
        for n in sorted(by_count):
            if by_count[n] and len(chosen) < count:
                chosen.append(by_count[n].pop(len(by_count[n]) // 2))
    return chosen


def _draw_panel(ax: Axes, item: PushTuple, predictions: Mapping[str, NDArray[np.float64]],
                styles: Mapping[str, tuple[str, Any]]) -> None:
    """One top view: before, ground truth after, each prediction ((N, 4, 4) float64, base
    frame) and the push arrow, in a square window around all of them."""
    outlines: list[NDArray[np.float64]] = []

    def draw(poses: NDArray[np.float64], zorder: int, **style: Any) -> None:
        for i in range(item.num_objects):
            outline = footprint(poses[i], item.sizes[i], int(item.shape_class[i]))
            ax.add_patch(Polygon(outline, closed=True, zorder=zorder, **style))
            outlines.append(outline)

    draw(item.poses_before, 1, **_BEFORE)
    draw(item.poses_after, 3, **_GROUND_TRUTH)
    for name, poses in predictions.items():
        colour, dashes = styles[name]
        draw(poses, 4, fill=False, edgecolor=colour, linestyle=dashes, linewidth=1.8)
    start = item.push_start[:2]
    end = start + float(item.push_distance) * np.array([np.cos(item.push_yaw),
                                                        np.sin(item.push_yaw)])
    ax.annotate("", xy=tuple(end), xytext=tuple(start), zorder=5,
                arrowprops={"arrowstyle": "-|>", "color": _PUSH_COLOUR, "lw": 2.0,
                            "mutation_scale": 16, "shrinkA": 0, "shrinkB": 0})
    ax.plot(*start, "o", color=_PUSH_COLOUR, ms=4, zorder=5)
    points = np.concatenate([*outlines, start[None], end[None]])
    centre = (points.max(axis=0) + points.min(axis=0)) / 2
    half = 0.55 * float((points.max(axis=0) - points.min(axis=0)).max()) + 0.01
    ax.set(xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half),
           aspect="equal", xlabel="x [m] (robot base frame)", ylabel="y [m] (robot base frame)",
           title=f"{item.num_objects} object{'s' * (item.num_objects > 1)}: sequence "
                 f"{int(item.sequence)}, push {int(item.step)}\npush point "
                 f"{100.0 * (float(item.push_start[2]) - float(item.table_z)):.1f} cm above "
                 "the table top")
    ax.grid(True, alpha=0.25)


def plot_predictions(
    models: Mapping[str, DynamicsModel], tuples: Sequence[PushTuple], path: Path, title: str,
    count: int = 6, *, omit: Collection[str] = ("static",),
) -> Path:
    """Top views of ``count`` tuples (spread over object counts): each object's footprint
    before the push (filled grey), after it (ground truth, black) and as each model predicts
    it (coloured, dashed), with the push (red arrow from its start point, over its length).

    Args:
        models: the backends, by name.
        tuples: the candidate tuples.
        path: the PNG to write.
        title: figure title.
        count: panels (three per row).
        omit: models evaluated but not drawn, because their prediction is "before" (the
            ``static`` model); the legend says so.

    Returns:
        ``path``.
    """
    chosen = _spread_over_counts(tuples, count)
    drawn = [name for name in models if name not in omit]
    styles = {name: _MODEL_STYLES[i % len(_MODEL_STYLES)] for i, name in enumerate(drawn)}
    columns = min(3, len(chosen))
    rows = math.ceil(len(chosen) / columns)
    figure = _new_figure(4.6 * columns, 4.6 * rows + 0.8)
    for index, item in enumerate(chosen):
        push = PushBatch(item.push_start[None].astype(np.float64),
                         np.array([float(item.push_yaw)]))
        objects = ObjectSet.before_push(item)
        predictions = {name: models[name].predict(item.poses_before[None], objects, push)[0]
                       for name in drawn}
        _draw_panel(figure.add_subplot(rows, columns, index + 1), item, predictions, styles)
    skipped = [name for name in models if name in omit]
    before_label = "before the push" + (f" (= the {', '.join(skipped)} model's prediction, "
                                        "not drawn again)" if skipped else "")
    handles = [Patch(label=before_label, **_BEFORE),
               Line2D([], [], color="black", linewidth=2.2, label="after (ground truth)"),
               *(Line2D([], [], color=styles[n][0], linestyle=styles[n][1], linewidth=1.8,
                        label=f"{n} prediction") for n in drawn),
               Line2D([], [], color=_PUSH_COLOUR, linewidth=2.0, marker=">", markevery=[-1],
                      label="push (start point → end)")]
    figure.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4),
                  frameon=False)
    figure.suptitle(f"{title}: top views of object footprints")
    return _save(figure, path)


def plot_equivariance_study(study: dict[str, Any], path: Path, title: str = "") -> Path:
    """Train vs test errors of each model (mean ± std, log scale), as a PNG.

    Left: position error [cm]; right: orientation error [deg]; per model one train and one
    test bar (mean over the evaluations, std as error bar), with each repeat's train error and
    mean test error as dots.

    Args:
        study: the result of :func:`~sqpd_core.dynamics.equivariance.equivariance_study`.
        path: the PNG to write.
        title: figure title.

    Returns:
        ``path``.
    """
    figure = _new_figure(9.0, 4.0, dpi=100)
    kinds = list(study)
    x = np.arange(len(kinds))
    for column, (quantity, unit) in enumerate((("position", "cm"), ("orientation", "deg"))):
        ax = figure.add_subplot(1, 2, column + 1)
        for offset, split, colour in ((-0.2, "train", "tab:blue"), (0.2, "test", "tab:orange")):
            key = f"{split}_{quantity}_{unit}"
            mean = np.array([study[k][key]["mean"] for k in kinds])
            std = np.array([study[k][key]["std"] for k in kinds])
            ax.bar(x + offset, mean, width=0.4, color=colour, label=split,
                   yerr=np.stack([np.minimum(std, 0.9 * mean), std]), capsize=4)
        for i, k in enumerate(kinds):
            rows = study[k]["per_repeat"]
            train = [row[f"train_{quantity}_{unit}"] for row in rows]
            test = [row[f"test_{quantity}_{unit}"]["mean"] for row in rows]
            ax.plot(np.full(len(rows), i - 0.2), train, ".", color="k", ms=3)
            ax.plot(np.full(len(rows), i + 0.2), test, ".", color="k", ms=3)
        ax.set(xticks=x, xticklabels=kinds, yscale="log", xlabel="model",
               ylabel=f"{quantity} error [{unit}]", title=f"{quantity}")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend()
    if title:
        figure.suptitle(title)
    return _save(figure, path)


def plot_finetune_curve(study: Mapping[str, Any], path: Path, title: str = "") -> Path:
    """The adaptation study's learning curve as a PNG: position [cm] and symmetry-aware
    orientation [deg] error on the held-out tuples against the number of recorded pushes, for
    the fine-tuned and the from-scratch model, with the unadapted model and the baselines as
    horizontal lines.

    Args:
        study: the result of :func:`~sqpd_core.dynamics.finetune.run_study`.
        path: the PNG to write.
        title: figure title (default: one naming the test set size).
    """
    figure = _new_figure(9.0, 3.8, dpi=100)
    pushes = study["pushes"]
    lines = [k for k in study if isinstance(study[k], Mapping) and "pos_err_cm" in study[k]
             and not isinstance(study[k]["pos_err_cm"], list)]
    for column, (key, label) in enumerate((("pos_err_cm", "position error [cm]"),
                                           ("rot_sym_err_deg", "orientation error [deg]"))):
        ax = figure.add_subplot(1, 2, column + 1)
        for kind, style in (("finetuned", "o-"), ("scratch", "s--")):
            ax.plot(pushes, study[kind][key], style, label=kind)
        for (name, colour) in zip(lines, ("0.3", "tab:red", "tab:purple", "tab:brown"),
                                  strict=False):
            ax.axhline(study[name][key], color=colour, linestyle=":", label=name)
        ax.set(xscale="log", xlabel="training tuples (labelled recorded pushes)",
               ylabel=label, xticks=pushes, xticklabels=[str(n) for n in pushes])
        ax.minorticks_off()
        ax.tick_params(axis="x", labelrotation=45)  # close sizes (100, 109) stay readable
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    figure.suptitle(title or f"fine-tuning on recorded pushes: {study['num_test_tuples']} "
                             "held-out tuples of the other cell")
    return _save(figure, path)
