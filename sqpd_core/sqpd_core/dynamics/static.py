"""The no-motion baseline: every object stays where it is."""

from __future__ import annotations

import numpy as np

from sqpd_core.dynamics.interface import ObjectSet, PushBatch


class StaticModel:
    """Predicts that no object moves: the floor any learned model must beat."""

    name = "static"

    def predict(self, poses: np.ndarray, objects: ObjectSet, push: PushBatch) -> np.ndarray:
        """Return a copy of ``poses`` ((K, N, 4, 4) float64, base frame); see DynamicsModel."""
        del objects, push  # the answer does not depend on them
        return poses.copy()
