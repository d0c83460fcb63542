"""Figures of a push dataset: displacement/rotation distributions and a labelled cloud."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sqpd_core.data.dataset import PushTuple  # noqa: E402
from sqpd_core.geometry import wrap_angle, yaw_of  # noqa: E402
from sqpd_core.perception.preprocess import PreprocessConfig  # noqa: E402
from sqpd_core.provenance import save_figure  # noqa: E402

MOVED_CM = 0.5  # an object counts as moved above this planar displacement [cm]


def object_motions(tuples: Iterable[PushTuple]) -> dict[int, dict[str, np.ndarray]]:
    """Per object count: ``{"displacement_cm": (M,) float64 planar displacement [cm],
    "rotation_deg": (M,) float64 |rotation about the base z axis| [deg]}`` of every object."""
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


def plot_motion_distributions(tuples: Iterable[PushTuple], path: Path,
                              title: str) -> dict[int, dict[str, Any]]:
    """Histograms of displacements and rotations per object count.

    Returns:
        Per object count: ``{"objects", "moved_fraction" (displacement > MOVED_CM),
        "displacement_cm_mean", "rotation_deg_mean"}``.
    """
    motions = object_motions(tuples)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    summary = {}
    displacement_bins, rotation_bins = np.linspace(0, 15, 61), np.linspace(0, 90, 61)
    for n, m in motions.items():
        label = f"{n} object{'s' * (n > 1)} ({len(m['displacement_cm'])} objects)"
        axes[0].hist(m["displacement_cm"], bins=displacement_bins, histtype="step", label=label,
                     density=True)
        axes[1].hist(m["rotation_deg"], bins=rotation_bins, histtype="step", label=label,
                     density=True)
        moved = m["displacement_cm"] > MOVED_CM
        summary[n] = {"objects": int(len(moved)), "moved_fraction": float(moved.mean()),
                      "displacement_cm_mean": float(m["displacement_cm"].mean()),
                      "rotation_deg_mean": float(m["rotation_deg"].mean())}
    axes[0].set(xlabel="planar displacement of each object in one push [cm]",
                ylabel="density [1/cm]",
                title=f"displacement ({displacement_bins[1] - displacement_bins[0]:g} cm bins)")
    axes[1].set(xlabel="|rotation about the base z axis| of each object in one push [deg]",
                ylabel="density [1/deg] (log scale)", yscale="log",
                title=f"rotation ({rotation_bins[1] - rotation_bins[0]:g} deg bins)")
    for ax in axes:
        ax.legend(title="scenes with")
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return summary


def plot_labelled_cloud(item: PushTuple, path: Path, title: str) -> None:
    """Top and side views of a tuple's stored cloud coloured by label, with the push.

    Label 0 (not an object: table points the camera noise lifted above the default
    preprocessing's table cut) is drawn as black crosses and counted.
    """
    cut_mm = 1000.0 * PreprocessConfig().table_margin
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), layout="constrained",
                             gridspec_kw={"width_ratios": [1.0, 1.25]})
    colours = plt.get_cmap("tab10")
    views = ((axes[0], 1, "y [m] (robot base frame)"),
             (axes[1], 2, "z [m] (robot base frame)"))
    for ax, column, ylabel in views:
        for label in np.unique(item.cloud_labels[item.cloud_labels > 0]):
            mine = item.cloud_labels == label
            name = str(item.names[int(label) - 1])
            ax.scatter(item.cloud[mine, 0], item.cloud[mine, column], s=2,
                       color=colours(int(label) % 10),
                       label=f"object {int(label) - 1} ({name}): {int(mine.sum())} points"
                       if column == 1 else None)
        table = item.cloud_labels == 0
        ax.scatter(item.cloud[table, 0], item.cloud[table, column], s=12, marker="x",
                   color="black", linewidths=0.8,
                   label=f"label 0 (table, above the cut): {int(table.sum())} points"
                   if column == 1 else None)
        ax.set(xlabel="x [m] (robot base frame)", ylabel=ylabel)
    start = item.push_start
    end = start[:2] + float(item.push_distance) * np.array([np.cos(item.push_yaw),
                                                            np.sin(item.push_yaw)])
    axes[0].annotate("", xy=tuple(end), xytext=tuple(start[:2]),
                     arrowprops={"arrowstyle": "-|>", "lw": 2, "color": "tab:red"})
    axes[0].plot([], [], color="tab:red", lw=2, label="push (start → end)")
    axes[0].set(aspect="equal", title="top view")
    axes[0].legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncols=2)
    axes[1].axhline(float(item.table_z) + cut_mm / 1000.0, color="tab:red", linestyle="--",
                    linewidth=1, label=f"table cut: table_z + {cut_mm:g} mm")
    axes[1].set(title="side view (heights exaggerated: axes not to scale)")
    axes[1].legend(fontsize=8, loc="upper right")
    fig.suptitle(f"{title}: the stored {len(item.cloud)}-point cloud, coloured by label")
    save_figure(fig, path, dpi=120)
    plt.close(fig)
