"""Figure of one simulated capture: depth image, label image and the preprocessed cloud.

The cloud panels show what :func:`~sqpd_core.perception.preprocess.preprocess_cloud` really
keeps: it cuts the table at ``table_z + table_margin`` (2 mm by default), and the simulated
camera's point noise (1 mm by default) lifts a few table points (label 0) above that cut, so
they stay in the 2048-point cloud. They are drawn and counted, not hidden.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from sim_bridge.cell.camera import CameraFrame  # noqa: E402
from sim_bridge.cell.config import CellConfig  # noqa: E402
from sqpd_core.geometry import transform_points  # noqa: E402
from sqpd_core.perception.preprocess import PreprocessConfig, preprocess_cloud  # noqa: E402
from sqpd_core.provenance import save_figure  # noqa: E402

_HEIGHT_RANGE_MM = 10.0  # the height histogram's window above the table top [mm]


def _draw_cloud_top(ax: Axes, cloud: NDArray[np.float32], labels: NDArray[np.integer]) -> None:
    """Top view of the cloud ((M, 3) float32, base frame [m]); label 0 as black crosses."""
    colours = plt.get_cmap("tab10")
    for label in np.unique(labels[labels > 0]):
        mine = labels == label
        ax.scatter(cloud[mine, 0], cloud[mine, 1], s=3, color=colours(int(label) % 10),
                   label=f"object {int(label) - 1}: {int(mine.sum())} points")
    table = labels == 0
    ax.scatter(cloud[table, 0], cloud[table, 1], s=14, marker="x", color="black",
               linewidths=0.9, label=f"label 0 (table): {int(table.sum())} points")
    ax.set(xlabel="x [m] (robot base frame)", ylabel="y [m] (robot base frame)",
           aspect="equal", title=f"{len(cloud)}-point cloud the preprocessing keeps, top view")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _draw_heights(ax: Axes, heights_mm: NDArray[np.float64], labels: NDArray[np.integer],
                  margin_mm: float) -> None:
    """Histogram of the kept points' heights above the table top ((M,) float64 [mm]) in the
    lowest ``_HEIGHT_RANGE_MM``, table (label 0) and object points stacked, with the cut."""
    bins = np.linspace(0.0, _HEIGHT_RANGE_MM, 41).tolist()
    ax.hist([heights_mm[labels == 0], heights_mm[labels > 0]], bins=bins, stacked=True,
            color=["black", "tab:blue"], label=["label 0 (table)", "objects"])
    ax.axvline(margin_mm, color="tab:red", linestyle="--",
               label=f"table cut: table_z + {margin_mm:g} mm")
    above = int((heights_mm > _HEIGHT_RANGE_MM).sum())
    ax.set(xlabel="height above the table top [mm]",
           ylabel=f"points per {bins[1] - bins[0]:g} mm bin",
           title=f"lowest {_HEIGHT_RANGE_MM:g} mm of the cloud ({above} points higher)")
    ax.legend(fontsize=8)


def plot_capture(frame: CameraFrame, cell: CellConfig, path: Path, rng: np.random.Generator,
                 title: str) -> None:
    """Depth [m], labels (0 = no object), and the preprocessed cloud in the base frame (top view
    and the heights just above the table, where the table cut is).

    Args:
        frame: one rendered capture (``points`` in the camera frame, ``camera_pose`` to base).
        cell: the cell (its table height and workspace drive the preprocessing).
        path: the PNG to write.
        rng: draws the preprocessing's resampling.
        title: figure title.
    """
    points = transform_points(frame.camera_pose, frame.points.reshape(-1, 3))
    config = PreprocessConfig(geometry=cell.geometry)
    cloud, labels = preprocess_cloud(points, frame.labels.reshape(-1), config, rng)
    assert labels is not None  # labels were given
    heights_mm = 1000.0 * (cloud[:, 2].astype(np.float64) - cell.geometry.table_z)
    fig, axes = plt.subplots(2, 2, figsize=(13.5, 10.0), layout="constrained")
    image = axes[0, 0].imshow(frame.depth, cmap="viridis")
    fig.colorbar(image, ax=axes[0, 0],
                 label="depth along the optical axis [m] (white: no valid depth)")
    axes[0, 0].set(xlabel="u [px]", ylabel="v [px]",
                   title=f"depth image ({frame.depth.shape[1]} x {frame.depth.shape[0]} px)")
    grey = np.array([[0.85, 0.85, 0.85, 1.0]])  # RGBA of label 0
    label_colours = ListedColormap(np.vstack([grey, plt.get_cmap("tab10")(np.arange(1, 10))]))
    axes[0, 1].imshow(frame.labels, cmap=label_colours, vmin=0, vmax=9,
                      interpolation="nearest")
    axes[0, 1].set(xlabel="u [px]", ylabel="v [px]",
                   title="ground-truth labels (grey: 0 = no object; label i + 1 = object i)")
    _draw_cloud_top(axes[1, 0], cloud, labels)
    _draw_heights(axes[1, 1], heights_mm, labels, 1000.0 * config.table_margin)
    table = int((labels == 0).sum())
    fig.suptitle(f"{title}\nworkspace crop + table cut at table_z + "
                 f"{1000.0 * config.table_margin:g} mm, resampled to {len(cloud)} points: "
                 f"{table} of them are table points that the point noise lifted above the cut")
    save_figure(fig, path, dpi=110)
    plt.close(fig)
