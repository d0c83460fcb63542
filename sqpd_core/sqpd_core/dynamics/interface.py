"""The contract every push dynamics backend implements (SQPD-Net, MLP, PyBullet, static)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sqpd_core.data.dataset import PushTuple


@dataclass(frozen=True)
class ObjectSet:
    """N superquadric objects of one scene.

    Attributes:
        poses: (N, 4, 4) float64, object poses in the robot base frame (superquadric body frames).
        sizes: (N, 3) float64, half-extents a1 a2 a3 [m], each > 0.
        e1: (N,) float64, north-south shape exponents, in [0.2, 1.7].
        e2: (N,) float64, east-west shape exponents, in [0.2, 1.7].
        table_z: height of the table top the objects rest on, base frame [m]. It travels with
            the scene to every backend: heights fed to the learned models are measured from it,
            and the physics baseline builds its table there.
    """

    poses: np.ndarray
    sizes: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    table_z: float

    def __post_init__(self) -> None:
        n = self.poses.shape[0] if self.poses.ndim == 3 else -1
        if self.poses.shape != (n, 4, 4):
            raise ValueError(f"poses: expected (N, 4, 4), got {self.poses.shape}")
        if self.sizes.shape != (n, 3):
            raise ValueError(f"sizes: expected ({n}, 3), got {self.sizes.shape}")
        for name in ("e1", "e2"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"{name}: expected ({n},), got {getattr(self, name).shape}")
        if not np.isfinite(self.table_z):
            raise ValueError(f"table_z: expected a finite height [m], got {self.table_z}")

    @classmethod
    def before_push(cls, item: PushTuple) -> ObjectSet:
        """The scene of a push tuple before its push (its shapes, poses and table height)."""
        return cls(item.poses_before, item.sizes, item.e1, item.e2, float(item.table_z))

    @property
    def num_objects(self) -> int:
        return int(self.poses.shape[0])


@dataclass(frozen=True)
class PushBatch:
    """One push for each of K sequences.

    Attributes:
        start: (K, 3) float64, push start point of the gripper tip [m], base frame.
        yaw: (K,) float64, push direction (cos yaw, sin yaw, 0) in the base frame [rad].
    """

    start: np.ndarray
    yaw: np.ndarray


class DynamicsModel(Protocol):
    """Predicts where every object is after one push, for K scenes at once.

    Implementations are stateless with respect to calls: the same inputs give the same outputs.
    """

    name: str

    def predict(self, poses: np.ndarray, objects: ObjectSet, push: PushBatch) -> np.ndarray:
        """One push step.

        Args:
            poses: (K, N, 4, 4) float64, current object poses, base frame, one scene per sequence.
            objects: the scene's shapes (its ``poses`` are the initial ones and are not used here).
            push: the K pushes, one per scene.

        Returns:
            (K, N, 4, 4) float64, the object poses after the push, base frame.
        """
        ...
