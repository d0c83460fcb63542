"""Figure of one simulated capture: depth image, label image and the labelled 2048-point cloud."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim_bridge.cell.camera import CameraFrame  # noqa: E402
from sim_bridge.cell.config import CellConfig  # noqa: E402
from sqpd_core.geometry import transform_points  # noqa: E402
from sqpd_core.perception.preprocess import PreprocessConfig, preprocess_cloud  # noqa: E402


def plot_capture(frame: CameraFrame, cell: CellConfig, path: Path, rng: np.random.Generator,
                 title: str) -> None:
    """Depth [m], labels (0 = none), and the preprocessed cloud in the base frame, top view."""
    points = transform_points(frame.camera_pose, frame.points.reshape(-1, 3))
    config = PreprocessConfig(geometry=cell.geometry)
    cloud, labels = preprocess_cloud(points, frame.labels.reshape(-1), config, rng)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    image = axes[0].imshow(frame.depth, cmap="viridis")
    fig.colorbar(image, ax=axes[0], label="depth [m] (white = NaN)")
    axes[0].set_title("/points2 depth (depth_camera_link, 320x288)")
    axes[1].imshow(frame.labels, cmap="tab10", vmin=0, vmax=9, interpolation="nearest")
    axes[1].set_title("ground-truth labels (0 = none)")
    axes[2].scatter(cloud[:, 0], cloud[:, 1], s=2, c=plt.get_cmap("tab10")(labels % 10))
    axes[2].set(xlabel="x [m, base]", ylabel="y [m, base]", aspect="equal",
                title="2048-point labelled cloud, table removed")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
