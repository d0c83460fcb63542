"""The report of one closed-loop task run (``sqpd demo``): a top view per MPC step and an HTML
page that strings them together with the run's summary.

Every figure is drawn on its own Agg canvas (no pyplot state) and written atomically
(:func:`sqpd_core.provenance.save_figure`). Everything is in the robot base frame, x y [m].
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon

from sqpd_core.cell import CellGeometry
from sqpd_core.dynamics.features import shape_class_from_exponents
from sqpd_core.dynamics.interface import ObjectSet
from sqpd_core.dynamics.plots import footprint
from sqpd_core.provenance import atomic_output, save_figure

__all__ = ["StepView", "plot_step", "write_report_page"]

#: Styles: the observed objects the step planned on (filled), the model's prediction after the
#: push (dashed), the next observation (solid blue) and the simulator's truth after (black).
_OBSERVED: dict[str, Any] = {"facecolor": "0.85", "edgecolor": "0.5", "linewidth": 1.0}
_PREDICTED: dict[str, Any] = {"fill": False, "edgecolor": "tab:orange", "linewidth": 1.8,
                              "linestyle": (0, (4, 2))}
_OBSERVED_AFTER: dict[str, Any] = {"fill": False, "edgecolor": "tab:blue", "linewidth": 1.6}
_TRUTH_AFTER: dict[str, Any] = {"fill": False, "edgecolor": "black", "linewidth": 1.0,
                                "linestyle": (0, (1, 1))}
_PUSH_COLOUR = "tab:red"
_CLOUD_COLOURS = ("tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


@dataclass(frozen=True)
class StepView:
    """What one MPC step saw, chose, predicted and got.

    Attributes:
        step: the step number (0 = the first push).
        cloud: (P, 3) float32 [m], the segmented scene cloud the step's observation came from.
        labels: (P,) uint32 segment labels of ``cloud`` (0 = no object).
        observed: the recognised objects the step planned on.
        predicted: (N, 4, 4) float64 poses the model predicted after the push, same objects as
            ``observed``; None for a planner without a model (random).
        observed_after: the next observation (after the push), or None at the end of the run.
        truth_after: (M, 4, 4) float64 true poses after the push (simulator), with
            ``true_sizes`` (M, 3) [m] and ``true_classes`` (M,) ShapeClass values; None on a
            real cell.
        push_start: (3,) float64 [m], the gripper tip's start point; ``push_yaw`` [rad] and
            ``push_distance`` [m] the planar direction and length.
        cost: the planner's cost of the chosen push.
        times_ms: wall times of the step's parts [ms] (perception, plan, prediction, ...).
    """

    step: int
    cloud: np.ndarray
    labels: np.ndarray
    observed: ObjectSet
    predicted: np.ndarray | None
    observed_after: ObjectSet | None
    truth_after: np.ndarray | None
    true_sizes: np.ndarray | None
    true_classes: np.ndarray | None
    push_start: np.ndarray
    push_yaw: float
    push_distance: float
    cost: float
    times_ms: Mapping[str, float]


def _outlines(poses: np.ndarray, sizes: np.ndarray, classes: np.ndarray) -> list[np.ndarray]:
    return [footprint(p, s, int(c)) for p, s, c in zip(poses, sizes, classes, strict=True)]


def plot_step(view: StepView, path: Path, title: str,
              cell: CellGeometry | None = None) -> Path:
    """Top view of one step: cloud by segment, observed objects, the push, predicted vs observed
    (and true) result. Returns ``path``."""
    cell = cell or CellGeometry()
    figure = Figure(figsize=(6.4, 6.0), dpi=100, layout="constrained")
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    (cx, cy), (sx, sy) = cell.workspace_center, cell.workspace_size
    ax.add_patch(Polygon([(cx - sx / 2, cy - sy / 2), (cx + sx / 2, cy - sy / 2),
                          (cx + sx / 2, cy + sy / 2), (cx - sx / 2, cy + sy / 2)],
                         fill=False, edgecolor="0.7", linewidth=0.8))
    classes = shape_class_from_exponents(view.observed.e1, view.observed.e2)
    for outline in _outlines(view.observed.poses, view.observed.sizes, classes):
        ax.add_patch(Polygon(outline, zorder=1, **_OBSERVED))
    for label in np.unique(view.labels):
        mask = view.labels == label
        colour = "0.6" if label == 0 else _CLOUD_COLOURS[int(label) % len(_CLOUD_COLOURS)]
        ax.scatter(view.cloud[mask, 0], view.cloud[mask, 1], s=1.0, c=colour, zorder=2,
                   linewidths=0)
    if view.truth_after is not None and view.true_sizes is not None \
            and view.true_classes is not None:
        for outline in _outlines(view.truth_after, view.true_sizes, view.true_classes):
            ax.add_patch(Polygon(outline, zorder=3, **_TRUTH_AFTER))
    if view.observed_after is not None:
        after_classes = shape_class_from_exponents(view.observed_after.e1,
                                                   view.observed_after.e2)
        for outline in _outlines(view.observed_after.poses, view.observed_after.sizes,
                                 after_classes):
            ax.add_patch(Polygon(outline, zorder=4, **_OBSERVED_AFTER))
    if view.predicted is not None:
        for outline in _outlines(view.predicted, view.observed.sizes, classes):
            ax.add_patch(Polygon(outline, zorder=5, **_PREDICTED))
    dx, dy = view.push_distance * math.cos(view.push_yaw), view.push_distance * math.sin(
        view.push_yaw)
    ax.annotate("", xy=(view.push_start[0] + dx, view.push_start[1] + dy),
                xytext=(view.push_start[0], view.push_start[1]), zorder=6,
                arrowprops={"arrowstyle": "-|>", "color": _PUSH_COLOUR, "linewidth": 2.0})
    ax.set_xlim(cx - sx / 2 - 0.03, cx + sx / 2 + 0.03)
    ax.set_ylim(cy - sy / 2 - 0.03, cy + sy / 2 + 0.03)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (base frame)")
    ax.set_ylabel("y [m]")
    ax.set_title(title, fontsize=10)
    legend = [Patch(label="observed (planned on)", **_OBSERVED),
              Line2D([], [], color=_PUSH_COLOUR, linewidth=2.0, label="chosen push"),
              Line2D([], [], color=_PREDICTED["edgecolor"], linestyle=_PREDICTED["linestyle"],
                     label="predicted after")]
    if view.observed_after is not None:
        legend.append(Line2D([], [], color=_OBSERVED_AFTER["edgecolor"],
                             label="observed after"))
    if view.truth_after is not None:
        legend.append(Line2D([], [], color="black", linestyle=_TRUTH_AFTER["linestyle"],
                             linewidth=1.0, label="true after (sim)"))
    ax.legend(handles=legend, loc="upper right", fontsize=7, framealpha=0.85)
    return save_figure(figure, path)


def write_report_page(path: Path, summary: Mapping[str, Any], step_pngs: Sequence[Path],
                      screenshot: Path | None = None) -> Path:
    """An HTML page of the run: the result line, the summary, each step's figure and line, and
    the live view's screenshot. Image paths are written relative to the page. Returns ``path``."""
    def rel(p: Path) -> str:
        return html.escape(str(Path(p).resolve().relative_to(path.parent.resolve())))

    steps = summary.get("steps_detail", [])
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>SQPD demo: {html.escape(str(summary.get('task')))}</title>",
        "<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto}"
        "img{max-width:100%;border:1px solid #ccc}pre{background:#f4f4f4;padding:1em;"
        "overflow-x:auto}</style></head><body>",
        f"<h1>{html.escape(str(summary.get('result_line', '')))}</h1>",
    ]
    for i, png in enumerate(step_pngs):
        line = steps[i]["line"] if i < len(steps) else ""
        parts += [f"<h2>Step {i}</h2><p>{html.escape(line)}</p>",
                  f"<img src='{rel(png)}' alt='step {i}'>"]
    if screenshot is not None:
        parts += ["<h2>Live view (browser)</h2>",
                  f"<img src='{rel(screenshot)}' alt='live view screenshot'>"]
    shown = {k: v for k, v in summary.items() if k != "steps_detail"}
    parts += ["<h2>Summary</h2>",
              f"<pre>{html.escape(json.dumps(shown, indent=2, default=str))}</pre>",
              "</body></html>"]
    with atomic_output(path) as tmp:
        tmp.write_text("\n".join(parts))
    return path
