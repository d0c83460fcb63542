"""Training of the superquadric recognition network (``sqpd train recognition``).

A sample is one object of one push tuple whose true segment (``cloud_labels``) holds at least
``min_points`` points. Each step jitters the cloud (appendix C.1 noise), builds the segment's
input (:func:`~sqpd_core.perception.recognition_net.segment_input`), turns input and target by
one random angle about z (SE(2) symmetry; the centring removes the translation) and scores the
prediction with the Gross-Boult loss on 512 points of the true surface. The true surfaces are
sampled once per distinct shape (sizes, exponents), 2048 body-frame points with a fixed seed,
and each step draws 512 of them.

Validation: :class:`~sqpd_core.perception.recognition_net.LearnedRecognizer` (the inference
path, post-processing included) on the true segments of ``val_limit`` evenly spaced validation
tuples: mean position error [cm], Chamfer distance to the true surface [cm] (500 points each)
and the shape class accuracy. ``best.pt`` is the lowest Chamfer distance.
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
from sqpd_core.perception.dgcnn import INPUT_SCALE
from sqpd_core.perception.metrics import chamfer_distance, position_error
from sqpd_core.perception.recognition_net import (
    LearnedRecognizer,
    RecNetConfig,
    RecognitionInputConfig,
    RecognitionNet,
    RecognizerConfig,
    gross_boult_loss,
    recognition_payload,
    segment_input,
)
from sqpd_core.perception.seg_training import LabelledClouds, jitter, rotate_z
from sqpd_core.superquadrics.sampling import sample_surface

SURFACE_CACHE_POINTS = 2048  # body-frame points sampled once per distinct true shape
SURFACE_POINTS = 512  # true surface points per sample and step (appendix C.1, n_g)
SURFACE_SEED = 0  # of the cached true surfaces
CHAMFER_POINTS = 500  # per surface, validation
CHAMFER_RESOLUTION = 8  # proposal mesh of those samples (speed only: 5 ms instead of 60 ms)


@dataclass(frozen=True)
class ObjectSamples:
    """The objects of a split with their clouds.

    Attributes:
        clouds: the labelled clouds; scene: (S,) int64, the cloud of each sample; label: (S,)
            int64, its label in that cloud (object index + 1); poses: (S, 4, 4) float64 base
            frame; sizes: (S, 3) float64 half-extents [m]; exponents: (S, 2) float64 e1 e2;
            shape_class: (S,) uint8.
    """

    clouds: LabelledClouds
    scene: np.ndarray
    label: np.ndarray
    poses: np.ndarray
    sizes: np.ndarray
    exponents: np.ndarray
    shape_class: np.ndarray

    @classmethod
    def from_dir(cls, directory: Path, min_points: int, limit: int | None = None,
                 progress: bool = True) -> ObjectSamples:
        """Every object with >= ``min_points`` cloud points, of all or ``limit`` evenly spaced
        tuples of the split."""
        paths = tuple_paths(directory)
        if limit is not None:
            paths = paths[::max(len(paths) // limit, 1)][:limit]
        clouds: list[np.ndarray] = []
        labels: list[np.ndarray] = []
        table_z: list[float] = []
        rows: list[tuple[Any, ...]] = []
        for path in tqdm(paths, desc=f"load {Path(directory).name}", disable=not progress,
                         mininterval=10.0):
            item = load_tuple(path)
            if not len(item.cloud):
                continue
            counts = np.bincount(item.cloud_labels, minlength=item.num_objects + 1)
            for i in range(item.num_objects):
                if counts[i + 1] >= min_points:
                    rows.append((len(clouds), i + 1, item.poses_before[i], item.sizes[i],
                                 (item.e1[i], item.e2[i]), item.shape_class[i]))
            clouds.append(item.cloud)
            labels.append(item.cloud_labels)
            table_z.append(float(item.table_z))
        if not rows:
            raise ValueError(f"{directory}: no object with {min_points} cloud points")
        scene, label, poses, sizes, exponents, shape = (np.array(c) for c in zip(*rows,
                                                                                 strict=True))
        return cls(LabelledClouds(np.stack(clouds), np.stack(labels), np.array(table_z)),
                   scene.astype(np.int64), label.astype(np.int64), poses, sizes,
                   exponents.astype(np.float64), shape.astype(np.uint8))


def surface_cache(samples: ObjectSamples) -> tuple[dict[tuple[float, ...], int], np.ndarray]:
    """Body-frame true surfaces per distinct shape: key (a1 a2 a3 e1 e2 rounded) -> row of the
    (U, SURFACE_CACHE_POINTS, 3) float64 [m] array."""
    rng = np.random.default_rng(SURFACE_SEED)
    keys: dict[tuple[float, ...], int] = {}
    surfaces: list[np.ndarray] = []
    for sizes, exponents in zip(samples.sizes, samples.exponents, strict=True):
        key = _shape_key(sizes, exponents)
        if key not in keys:
            keys[key] = len(surfaces)
            surfaces.append(sample_surface(sizes, exponents[0], exponents[1],
                                           SURFACE_CACHE_POINTS, rng))
    return keys, np.stack(surfaces)


def _shape_key(sizes: np.ndarray, exponents: np.ndarray) -> tuple[float, ...]:
    return tuple(np.round(np.concatenate([sizes, exponents]), 6).tolist())


@dataclass(eq=False)
class RecognitionTask:
    """:class:`~sqpd_core.perception.training_loop.TrainingTask` of the recognition network."""

    net: RecognitionNet
    train: ObjectSamples
    val: ObjectSamples
    inputs: RecognitionInputConfig
    noise_std: float = 0.001  # jitter magnitude sigma [m]
    score_name: str = "val_chamfer_cm"
    higher_is_better: bool = False

    def __post_init__(self) -> None:
        self._keys, self._surfaces = surface_cache(self.train)

    @property
    def num_train(self) -> int:
        return len(self.train.scene)

    def counts(self) -> dict[str, int]:
        return {"num_train_tuples": len(self.train.clouds.clouds),
                "num_val_tuples": len(self.val.clouds.clouds),
                "num_train_samples": len(self.train.scene),
                "num_val_samples": len(self.val.scene)}

    def loss(self, indices: np.ndarray, rng: np.random.Generator) -> torch.Tensor:
        inputs, targets = [], []
        clouds = self.train.clouds
        for i in indices:
            scene = self.train.scene[i]
            cloud = jitter(clouds.clouds[scene].astype(np.float64), self.noise_std, rng)
            flagged, centre = segment_input(cloud, clouds.labels[scene] == self.train.label[i],
                                            float(clouds.table_z[scene]), self.inputs, rng)
            angle = rng.uniform(0.0, 2.0 * math.pi)
            flagged[:, :3] = rotate_z(flagged[:, :3], angle)
            body = self._surfaces[self._keys[_shape_key(self.train.sizes[i],
                                                        self.train.exponents[i])]]
            body = body[rng.choice(len(body), SURFACE_POINTS, replace=False)]
            pose = self.train.poses[i]
            surface = (body @ pose[:3, :3].T + pose[:3, 3] - centre) * INPUT_SCALE
            inputs.append(flagged)
            targets.append(rotate_z(surface, angle))
        batch = torch.from_numpy(np.stack(inputs)).transpose(1, 2)
        surface = torch.from_numpy(np.stack(targets).astype(np.float32))
        return gross_boult_loss(self.net(batch), surface)

    def validate(self) -> dict[str, float]:
        self.net.eval()
        recognizer = LearnedRecognizer(self.net, RecognizerConfig(inputs=self.inputs))
        return recognition_scores(recognizer, self.val)

    def payload(self, provenance: Mapping[str, Any]) -> dict[str, Any]:
        return recognition_payload(self.net, self.inputs,
                                   {**provenance, "noise_std": self.noise_std})


def recognition_scores(recognizer: LearnedRecognizer, samples: ObjectSamples
                       ) -> dict[str, float]:
    """Position error [cm], Chamfer [cm] and class accuracy of ``recognizer`` on the true
    segments of ``samples`` (means over its objects)."""
    position, chamfer, right = [], [], []
    clouds = samples.clouds
    rng = np.random.default_rng(SURFACE_SEED)
    for scene in np.unique(samples.scene):
        rows = np.flatnonzero(samples.scene == scene)
        keep = np.isin(clouds.labels[scene], samples.label[rows])
        labels = np.where(keep, clouds.labels[scene], 0)
        fits = recognizer.recognise(clouds.clouds[scene], labels, float(clouds.table_z[scene]))
        for row, fit in zip(rows[np.argsort(samples.label[rows])], fits, strict=True):
            position.append(position_error(fit.pose, samples.poses[row]))
            chamfer.append(chamfer_distance(
                sample_surface(fit.sizes, fit.e1, fit.e2, CHAMFER_POINTS, rng, pose=fit.pose,
                               resolution=CHAMFER_RESOLUTION),
                sample_surface(samples.sizes[row], samples.exponents[row, 0],
                               samples.exponents[row, 1], CHAMFER_POINTS, rng,
                               pose=samples.poses[row], resolution=CHAMFER_RESOLUTION)))
            right.append(int(fit.shape_class) == int(samples.shape_class[row]))
    return {"val_position_cm": 100 * float(np.mean(position)),
            "val_chamfer_cm": 100 * float(np.mean(chamfer)),
            "val_class_accuracy": float(np.mean(right))}


def build_recognition_task(train_dir: Path, val_dir: Path, *, points: int, val_limit: int,
                           noise_std: float, seed: int, min_points: int = 15,
                           progress: bool = True) -> RecognitionTask:
    """Load the splits' objects and a seeded fresh network (default :class:`RecNetConfig`)."""
    train = ObjectSamples.from_dir(train_dir, min_points, progress=progress)
    val = ObjectSamples.from_dir(val_dir, min_points, limit=val_limit, progress=progress)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = RecognitionNet(RecNetConfig())
    return RecognitionTask(net, train, val, RecognitionInputConfig(num_points=points),
                           noise_std=noise_std)
