"""Push tuples encoded once as network samples (one sample per ego object) and batched."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from sqpd_core.data.dataset import PushTuple, load_tuple, tuple_paths
from sqpd_core.dynamics.augmentation import augment
from sqpd_core.dynamics.features import (
    EgoBatch,
    FeatureFrame,
    SceneFeatures,
    encode_scene,
    motion_labels,
)
from sqpd_core.superquadrics import EXPONENT_MIN
from sqpd_core.superquadrics.symmetry import shape_symmetry, yaw_symmetry_order

__all__ = ["PushSampleDataset"]


class PushSampleDataset:
    """The push tuples of one split, encoded once (one sample per ego object).

    Attributes:
        features: (S, N) scenes padded to the largest object count N of the split.
        targets: (S, N, 3) float32 labels ``(dx [m], dy [m], dtheta [rad])`` in the model's
            frame (aligned body frame of the pose before the push for SQPD-Net, base frame for
            the baseline); zero for padding.
        yaw_order: (S, N) int64 yaw symmetry order of each object before the push
            (:func:`~sqpd_core.superquadrics.symmetry.yaw_symmetry_order`: 0 = round about the
            vertical, else 1, 2 or 4), for the symmetry-aware loss; 1 for padding.
    """

    def __init__(self, features: SceneFeatures, targets: torch.Tensor,
                 yaw_order: torch.Tensor) -> None:
        if yaw_order.shape != targets.shape[:2]:
            raise ValueError(f"yaw_order: expected {tuple(targets.shape[:2])}, "
                             f"got {tuple(yaw_order.shape)}")
        self.features = features
        self.targets = targets
        self.yaw_order = yaw_order

    @classmethod
    def from_tuples(cls, tuples: Sequence[PushTuple], frame: FeatureFrame) -> PushSampleDataset:
        """Encode ``tuples`` (ground-truth shape classes) for a model reading ``frame``."""
        if not tuples:
            raise ValueError("no push tuples to encode")
        s, n = len(tuples), max(t.num_objects for t in tuples)
        poses_before = np.tile(np.eye(4), (s, n, 1, 1))
        poses_after = poses_before.copy()
        sizes, exponents = np.ones((s, n, 3)), np.full((s, n, 2), EXPONENT_MIN)
        shape_class, mask = np.zeros((s, n), np.uint8), np.zeros((s, n), bool)
        yaw_order = np.ones((s, n), np.int64)
        for row, t in enumerate(tuples):
            m = t.num_objects
            yaw_order[row, :m] = [
                yaw_symmetry_order(t.poses_before[i, :3, :3],
                                   shape_symmetry(t.sizes[i], float(t.e1[i]), float(t.e2[i])))
                for i in range(m)]
            poses_before[row, :m], poses_after[row, :m] = t.poses_before, t.poses_after
            sizes[row, :m] = t.sizes
            exponents[row, :m] = np.stack([t.e1, t.e2], axis=-1)
            shape_class[row, :m], mask[row, :m] = t.shape_class, True
        features, aligned = encode_scene(
            poses_before, sizes, exponents, shape_class,
            np.stack([t.push_start for t in tuples]), np.array([t.push_yaw for t in tuples]),
            np.array([t.table_z for t in tuples]), frame=frame, mask=mask,
        )
        labels = motion_labels(aligned.poses, aligned.apply(poses_after), frame)
        labels = np.where(mask[..., None], labels, 0.0)
        return cls(features, torch.from_numpy(labels.astype(np.float32)),
                   torch.from_numpy(yaw_order))

    @classmethod
    def from_dir(
        cls, directory: Path, frame: FeatureFrame, *, progress: bool = False
    ) -> PushSampleDataset:
        """Load and encode every tuple of a split directory (see :mod:`sqpd_core.data.dataset`)."""
        paths = tuple_paths(Path(directory))
        if not paths:
            raise ValueError(f"{directory}: no push tuples found")
        tuples = [load_tuple(p) for p in tqdm(paths, desc=f"load {Path(directory).name}",
                                              disable=not progress, leave=False)]
        return cls.from_tuples(tuples, frame)

    @property
    def num_scenes(self) -> int:
        return int(self.features.mask.shape[0])

    @property
    def num_samples(self) -> int:
        return int(self.features.mask.sum())

    def to(self, device: torch.device | str) -> PushSampleDataset:
        """The same samples on ``device``."""
        f = self.features
        return PushSampleDataset(
            SceneFeatures(f.objects.to(device), f.action.to(device), f.mask.to(device)),
            self.targets.to(device), self.yaw_order.to(device))

    def all_samples(self) -> tuple[EgoBatch, torch.Tensor, torch.Tensor]:
        """Every ego sample (un-augmented), its (B, 3) float32 label and (B,) int64 yaw
        symmetry order."""
        mask = self.features.mask
        return self.features.egos(), self.targets[mask], self.yaw_order[mask]

    def iter_batches(
        self,
        batch_size: int,
        *,
        generator: torch.Generator | None = None,
        noise_std: float = 0.0,
    ) -> Iterator[tuple[EgoBatch, torch.Tensor, torch.Tensor]]:
        """Batches of ``batch_size`` scenes, flattened to their real egos.

        Args:
            batch_size: scenes per batch (the last batch may be smaller).
            generator: if given, the scene order is shuffled with it (and the noise drawn
                from it); if None, scenes come in order.
            noise_std: sigma of :func:`~sqpd_core.dynamics.augmentation.augment` (needs
                ``generator``); 0 = no augmentation.

        Yields:
            (ego batch, (B, 3) float32 labels, (B,) int64 yaw symmetry orders).
        """
        if noise_std > 0.0 and generator is None:
            raise ValueError("augmentation needs a generator")
        order = (torch.randperm(self.num_scenes, generator=generator) if generator is not None
                 else torch.arange(self.num_scenes))
        device = self.features.mask.device
        for start in range(0, self.num_scenes, batch_size):
            index = order[start:start + batch_size].to(device)
            features = self.features.select(index)
            if generator is not None and noise_std > 0.0:
                features = augment(features, noise_std, generator)
            yield (features.egos(), self.targets[index][features.mask],
                   self.yaw_order[index][features.mask])
