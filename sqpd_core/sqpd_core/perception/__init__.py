"""Perception: point-cloud preprocessing, segmentation and superquadric recognition."""

from sqpd_core.perception.fitting import (
    FitConfig,
    FittedSuperquadric,
    fit_objects,
    fit_superquadric,
)
from sqpd_core.perception.segmentation import (
    GeometricSegmenter,
    SegmentationConfig,
    Segmenter,
    segment_cloud,
)
from sqpd_core.perception.table import TableConfig, TableFit, fit_table, remove_table

__all__ = [
    "FitConfig",
    "FittedSuperquadric",
    "GeometricSegmenter",
    "SegmentationConfig",
    "Segmenter",
    "TableConfig",
    "TableFit",
    "fit_objects",
    "fit_superquadric",
    "fit_table",
    "remove_table",
    "segment_cloud",
]
