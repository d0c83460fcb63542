"""Training of the DGCNN segmentation network (``sqpd train segmentation``).

Samples are the labelled 2048-point clouds of push tuples (base frame, table cut). Each step
draws, per cloud, a random subsample of ``points`` points, jitters every point by ``m v``
(``v`` uniform on the unit sphere, ``m ~ N(0, noise_std)``, appendix C.1), centres it as
:func:`~sqpd_core.perception.dgcnn.normalise_cloud` does and turns it by a random angle about
z (the task is SE(2)-symmetric; the centring removes the translation). Validation: the mean mIoU
and object-count accuracy of :class:`~sqpd_core.perception.dgcnn.LearnedSegmenter` (the whole
inference path, on the full clouds) over ``val_limit`` evenly spaced validation clouds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from sqpd_core.data.dataset import load_tuple, tuple_paths
from sqpd_core.perception.dgcnn import (
    InferenceConfig,
    LearnedSegmenter,
    SegmentationNet,
    SegNetConfig,
    hungarian_loss,
    normalise_cloud,
    segmentation_payload,
)
from sqpd_core.perception.metrics import segmentation_score


@dataclass(frozen=True)
class LabelledClouds:
    """Labelled clouds of a split.

    Attributes:
        clouds: (T, M, 3) float32, base frame [m]; labels: (T, M) uint8, 0 = none, i = object
            i - 1; table_z: (T,) float64 [m].
    """

    clouds: np.ndarray
    labels: np.ndarray
    table_z: np.ndarray

    @classmethod
    def from_dir(cls, directory: Path, limit: int | None = None,
                 progress: bool = True) -> LabelledClouds:
        """The tuples of a split that carry a cloud: all, or ``limit`` of them evenly spaced
        (consecutive tuples are pushes of one scene)."""
        paths = tuple_paths(directory)
        if limit is not None:
            paths = paths[::max(len(paths) // limit, 1)][:limit]
        clouds, labels, table_z = [], [], []
        for path in tqdm(paths, desc=f"load {Path(directory).name}", disable=not progress,
                         mininterval=10.0):
            item = load_tuple(path)
            if len(item.cloud):
                clouds.append(item.cloud)
                labels.append(item.cloud_labels)
                table_z.append(float(item.table_z))
        if not clouds:
            raise ValueError(f"{directory}: no tuple with a cloud")
        return cls(np.stack(clouds), np.stack(labels), np.array(table_z))


def jitter(points: np.ndarray, noise_std: float, rng: np.random.Generator) -> np.ndarray:
    """``x + m v``: v uniform on the unit sphere, m ~ N(0, noise_std) [m]; (N, 3) float64."""
    direction = rng.normal(size=points.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return points + rng.normal(0.0, noise_std, size=(len(points), 1)) * direction


def rotate_z(points: np.ndarray, angle: float) -> np.ndarray:
    """(N, 3) points turned by ``angle`` [rad] about the z axis through the origin."""
    c, s = math.cos(angle), math.sin(angle)
    return points @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(eq=False)
class SegmentationTask:
    """:class:`~sqpd_core.perception.training_loop.TrainingTask` of the segmentation network."""

    net: SegmentationNet
    train: LabelledClouds
    val: LabelledClouds
    points: int = 512  # subsample per training cloud
    noise_std: float = 0.001  # jitter magnitude sigma [m]
    score_name: str = "val_miou"
    higher_is_better: bool = True

    @property
    def num_train(self) -> int:
        return len(self.train.clouds)

    def counts(self) -> dict[str, int]:
        train, val = len(self.train.clouds), len(self.val.clouds)
        return {"num_train_tuples": train, "num_val_tuples": val, "num_train_samples": train,
                "num_val_samples": val}

    def loss(self, indices: np.ndarray, rng: np.random.Generator) -> torch.Tensor:
        inputs, labels = [], []
        for i in indices:
            chosen = rng.choice(self.train.clouds.shape[1], self.points, replace=False)
            cloud = jitter(self.train.clouds[i][chosen].astype(np.float64), self.noise_std, rng)
            normalised = normalise_cloud(cloud, float(self.train.table_z[i]))
            inputs.append(rotate_z(normalised, rng.uniform(0.0, 2.0 * math.pi)))
            labels.append(self.train.labels[i][chosen].astype(np.int64))
        batch = torch.from_numpy(np.stack(inputs).astype(np.float32)).transpose(1, 2)
        return hungarian_loss(self.net(batch), torch.from_numpy(np.stack(labels)))

    def validate(self) -> dict[str, float]:
        self.net.eval()
        miou, count = [], []
        config = InferenceConfig(num_points=self.points)
        for cloud, labels, table_z in zip(self.val.clouds, self.val.labels, self.val.table_z,
                                          strict=True):
            segmenter = LearnedSegmenter(self.net, float(table_z), config)
            score = segmentation_score(labels, segmenter.segment(cloud))
            miou.append(score.miou)
            count.append(score.count_correct)
        return {"val_miou": float(np.mean(miou)), "val_count_accuracy": float(np.mean(count))}

    def payload(self, provenance: Mapping[str, Any]) -> dict[str, Any]:
        return segmentation_payload(self.net, {**provenance, "points": self.points,
                                               "noise_std": self.noise_std})


def build_segmentation_task(train_dir: Path, val_dir: Path, *, points: int, val_limit: int,
                            noise_std: float, seed: int, progress: bool = True
                            ) -> SegmentationTask:
    """Load the splits and a seeded fresh network (default :class:`SegNetConfig`)."""
    train = LabelledClouds.from_dir(train_dir, progress=progress)
    val = LabelledClouds.from_dir(val_dir, limit=val_limit, progress=progress)
    slots = int(max(train.labels.max(), SegNetConfig().num_slots))
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = SegmentationNet(SegNetConfig(num_slots=slots))
    return SegmentationTask(net, train, val, points=points, noise_std=noise_std)
