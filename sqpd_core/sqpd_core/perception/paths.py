"""Perception paths: a segmenter and a recogniser behind one interface, chosen by name.

``geometric`` needs no training: locally convex clustering
(:mod:`~sqpd_core.perception.segmentation`), segments that one superquadric fits badly split in
two (:mod:`~sqpd_core.perception.splitting`), and the superquadric fit resting on the table
(:mod:`~sqpd_core.perception.fitting`). ``learned`` is the appendix C.1 pair of networks with
the shipped weights. The nodes and ``sqpd eval perception`` build their path here, so both run
the same thing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sqpd_core.perception.fitting import FitConfig, FittedSuperquadric, fit_objects
from sqpd_core.perception.segmentation import GeometricSegmenter, SegmentationConfig
from sqpd_core.perception.splitting import SplitConfig

#: (points (M, 3) [m] base frame, labels (M,), table_z [m], rng) -> the recognised objects.
Recognizer = Callable[[np.ndarray, np.ndarray, float, np.random.Generator],
                      list[FittedSuperquadric]]
#: (points (M, 3) [m] base frame, camera position (3,) [m] base frame) -> (M,) uint32 labels.
SegmentFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]

PATHS = ("geometric", "learned")


def capture_viewpoint(arm_id: str = "panda") -> np.ndarray:
    """(3,) float64 camera position [m, base frame] at the capture pose: forward kinematics of
    :data:`~sqpd_core.cell.DEFAULT_CAPTURE_JOINTS` times the nominal hand-to-camera mount. The
    segmenter only needs it roughly (it orients normals towards the camera)."""
    from sqpd_core.cell import DEFAULT_CAPTURE_JOINTS, DEFAULT_HAND_TO_CAMERA
    from sqpd_core.kinematics import arm_model

    hand = arm_model(arm_id).hand_pose(DEFAULT_CAPTURE_JOINTS)
    return np.asarray((hand @ np.asarray(DEFAULT_HAND_TO_CAMERA))[:3, 3], dtype=np.float64)


@dataclass(frozen=True, eq=False)
class PerceptionPath:
    """A table-free scene cloud -> labels -> superquadrics.

    Attributes:
        name: one of :data:`PATHS`.
        segment: the segmenter.
        recognize: the recogniser.
        description: what the path runs (with weights' provenance where learned).
    """

    name: str
    segment: SegmentFunction
    recognize: Recognizer
    description: str


def _geometric(segmentation: SegmentationConfig, splitting: SplitConfig, fitting: FitConfig,
               table_z: float, seed: int) -> PerceptionPath:
    def segment(points: np.ndarray, viewpoint: np.ndarray) -> np.ndarray:
        return GeometricSegmenter(segmentation, viewpoint, table_z, splitting, fitting,
                                  seed).segment(points)

    def recognize(points: np.ndarray, labels: np.ndarray, table_z: float,
                  rng: np.random.Generator) -> list[FittedSuperquadric]:
        return fit_objects(points, labels, table_z, fitting, rng)

    return PerceptionPath("geometric", segment, recognize,
                          "locally convex clustering, join / split by fit error, superquadric "
                          "fit on the table plane")


def _learned(table_z: float, num_threads: int | None) -> PerceptionPath:
    from sqpd_core.perception.dgcnn import load_segmenter  # torch: only for this path
    from sqpd_core.perception.recognition_net import load_recognizer

    segmenter = load_segmenter(table_z=table_z, num_threads=num_threads)
    recognizer = load_recognizer(num_threads=num_threads)

    def segment(points: np.ndarray, viewpoint: np.ndarray) -> np.ndarray:
        return segmenter.segment(points)

    def recognize(points: np.ndarray, labels: np.ndarray, table_z: float,
                  rng: np.random.Generator) -> list[FittedSuperquadric]:
        return recognizer.recognise(points, labels, table_z)

    return PerceptionPath("learned", segment, recognize,
                          "DGCNN segmentation + recognition network (appendix C.1), shipped "
                          "weights")


def perception_path(name: str, *, table_z: float, seed: int = 0,
                    num_threads: int | None = None) -> PerceptionPath:
    """The path called ``name`` with its default settings.

    Args:
        name: one of :data:`PATHS`.
        table_z: the table height the objects rest on [m] (base frame).
        seed: seeds the segmenter's random draws, the same for every cloud.
        num_threads: torch threads of the learned path (None = every usable CPU).

    Raises:
        ValueError: for an unknown name.
    """
    if name == "geometric":
        return _geometric(SegmentationConfig(), SplitConfig(), FitConfig(), table_z, seed)
    if name == "learned":
        return _learned(table_z, num_threads)
    raise ValueError(f"unknown perception path {name!r}; choose from {PATHS}")
