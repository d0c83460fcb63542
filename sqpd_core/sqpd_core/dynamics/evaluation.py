"""Comparing dynamics backends on the same tuples, and plotting predictions.

The metrics are defined in docs/ARCHITECTURE.md, "Metrics".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sqpd_core.data.dataset import PushTuple  # noqa: E402
from sqpd_core.dynamics.interface import DynamicsModel, ObjectSet, PushBatch  # noqa: E402
from sqpd_core.dynamics.training import evaluate_model  # noqa: E402


def _flatten(summary: Mapping[str, Any]) -> dict[str, Any]:
    return {"count": summary["count"],
            "pos_err_cm": summary["position_cm"]["mean"],
            "pos_err_cm_std": summary["position_cm"]["std"],
            "rot_err_deg": summary["orientation_deg"]["mean"],
            "rot_err_deg_std": summary["orientation_deg"]["std"]}


def evaluate_models(models: Mapping[str, DynamicsModel], tuples: Sequence[PushTuple],
                    progress: bool = False) -> dict[str, Any]:
    """``{"num_tuples": n, "models": {name: {"pos_err_cm", "rot_err_deg", ..., "by_num_objects":
    {"1": {...}, ...}}}}``: every model on exactly the same tuples."""
    report: dict[str, Any] = {"num_tuples": len(tuples), "models": {}}
    for name, model in models.items():
        result = evaluate_model(model, tuples, progress=progress)
        entry = _flatten(result["overall"])
        entry["by_num_objects"] = {n: _flatten(s) for n, s in result["by_num_objects"].items()}
        report["models"][name] = entry
    return report


def _outline(ax, pose: np.ndarray, size: np.ndarray, **style) -> None:
    """Top-view outline of an object's bounding box (body axes projected on the table)."""
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    world = (corners * size) @ pose[:3, :3].T + pose[:3, 3]
    from scipy.spatial import ConvexHull

    hull = ConvexHull(world[:, :2])
    loop = np.append(hull.vertices, hull.vertices[0])
    ax.plot(world[loop, 0], world[loop, 1], **style)


def plot_predictions(models: Mapping[str, DynamicsModel], tuples: Sequence[PushTuple],
                     path: Path, title: str, count: int = 6) -> None:
    """Top views of ``count`` tuples (spread over object counts): before (grey), ground truth
    after (black) and each model's prediction (colour), with the push arrow."""
    by_count: dict[int, list[PushTuple]] = {}
    for t in tuples:
        by_count.setdefault(t.num_objects, []).append(t)
    chosen = []
    while len(chosen) < count and any(by_count.values()):
        for n in sorted(by_count):
            if by_count[n] and len(chosen) < count:
                chosen.append(by_count[n].pop(len(by_count[n]) // 2))
    colours = dict(zip(models, plt.get_cmap("tab10").colors, strict=False))
    fig, axes = plt.subplots(1, len(chosen), figsize=(4 * len(chosen), 4.4), squeeze=False)
    for ax, t in zip(axes[0], chosen, strict=True):
        objects = ObjectSet.before_push(t)
        push = PushBatch(t.push_start[None].astype(np.float64), np.array([float(t.push_yaw)]))
        for i in range(t.num_objects):
            _outline(ax, t.poses_before[i], t.sizes[i], color="0.7", lw=1)
            _outline(ax, t.poses_after[i], t.sizes[i], color="k", lw=2)
        for name, model in models.items():
            predicted = model.predict(t.poses_before[None], objects, push)[0]
            for i in range(t.num_objects):
                _outline(ax, predicted[i], t.sizes[i], color=colours[name], lw=1.2, ls="--",
                         label=name if i == 0 else None)
        start = t.push_start[:2]
        end = start + float(t.push_distance) * np.array([np.cos(t.push_yaw), np.sin(t.push_yaw)])
        ax.annotate("", xy=end, xytext=start, arrowprops={"arrowstyle": "->", "color": "r"})
        ax.set(aspect="equal", title=f"{t.num_objects} obj, seq {int(t.sequence)}/{int(t.step)}",
               xlabel="x [m]", ylabel="y [m]")
    axes[0][0].plot([], [], color="0.7", label="before")
    axes[0][0].plot([], [], color="k", lw=2, label="after (ground truth)")
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
