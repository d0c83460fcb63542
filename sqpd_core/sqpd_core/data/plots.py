"""Figures of a push dataset: displacement/rotation distributions and a labelled cloud."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sqpd_core.data.dataset import PushTuple  # noqa: E402
from sqpd_core.geometry import wrap_angle, yaw_of  # noqa: E402


def object_motions(tuples: Iterable[PushTuple]) -> dict[int, dict[str, np.ndarray]]:
    """Per object count: planar displacement [cm] and |rotation about z| [deg] of every object."""
    out: dict[int, dict[str, list[float]]] = {}
    for t in tuples:
        dxy = np.linalg.norm(t.poses_after[:, :2, 3] - t.poses_before[:, :2, 3], axis=1) * 100
        # rotation about world z of R_after R_before^T: valid whichever body axis points up
        relative = t.poses_after[:, :3, :3] @ np.swapaxes(t.poses_before[:, :3, :3], -1, -2)
        dyaw = np.degrees(np.abs(wrap_angle(yaw_of(relative))))
        entry = out.setdefault(t.num_objects, {"displacement_cm": [], "rotation_deg": []})
        entry["displacement_cm"] += dxy.tolist()
        entry["rotation_deg"] += dyaw.tolist()
    return {n: {k: np.asarray(v) for k, v in d.items()} for n, d in sorted(out.items())}


def plot_motion_distributions(tuples: Iterable[PushTuple], path: Path, title: str) -> dict:
    """Histogram of displacements and rotations per object count; returns summary figures."""
    motions = object_motions(tuples)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    summary = {}
    for n, m in motions.items():
        axes[0].hist(m["displacement_cm"], bins=np.linspace(0, 15, 61), histtype="step",
                     label=f"{n} object{'s' * (n > 1)}", density=True)
        axes[1].hist(m["rotation_deg"], bins=np.linspace(0, 90, 61), histtype="step",
                     label=f"{n} object{'s' * (n > 1)}", density=True)
        moved = m["displacement_cm"] > 0.5
        summary[n] = {"objects": int(len(moved)), "moved_fraction": float(moved.mean()),
                      "displacement_cm_mean": float(m["displacement_cm"].mean()),
                      "rotation_deg_mean": float(m["rotation_deg"].mean())}
    axes[0].set(xlabel="planar displacement of each object [cm]", ylabel="density")
    axes[1].set(xlabel="|rotation about z| of each object [deg]", yscale="log")
    for ax in axes:
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return summary


def plot_labelled_cloud(item: PushTuple, path: Path, title: str) -> None:
    """Top and side views of a tuple's 2048-point cloud coloured by label, with the push."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    colours = plt.get_cmap("tab10")(item.cloud_labels % 10)
    cloud = item.cloud
    for ax, (a, b), names in zip(axes, [(0, 1), (0, 2)], [("x", "y"), ("x", "z")], strict=True):
        ax.scatter(cloud[:, a], cloud[:, b], s=2, c=colours)
        ax.set(xlabel=f"{names[0]} [m, base]", ylabel=f"{names[1]} [m, base]", aspect="equal")
    start = item.push_start
    direction = np.array([np.cos(item.push_yaw), np.sin(item.push_yaw)])
    end = start[:2] + float(item.push_distance) * direction
    axes[0].annotate("", xy=end, xytext=start[:2], arrowprops={"arrowstyle": "->", "lw": 2})
    axes[0].set_title("top view, push arrow; colour = label (0 = none)")
    axes[1].set_title("side view")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
