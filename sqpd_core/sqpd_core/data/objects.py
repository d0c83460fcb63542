"""The paper's object library (appendix D.1): 9 known + 9 unknown boxes and cylinders.

Sizes are the realised sizes of the authors' generator, in cm on a 2 mm
grid, converted here to metres. Boxes are (x, y, z) full extents, cylinders (radius, height).
Masses come from real densities: box 737 kg/m³ (pine-like wood), cylinder 585 kg/m³.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray


class ShapeClass(IntEnum):
    """What kind of primitive an object is. Decides shape alignment (appendix C.2)."""

    BOX = 0
    CYLINDER = 1


# e2 (the east-west exponent: the cross-section about body z) separates the two classes of the
# object library: 0.2 = square cross-section (box), 1.0 = round (cylinder). The midpoint 0.6 is
# 0.4 away from both, so a recognised box with e2 = 0.2 +- 0.1 (or a cylinder with 1.0 +- 0.3)
# is classified right with a wide margin. e1 is 0.2 for both classes and does not decide.
BOX_E2_THRESHOLD = 0.6


def shape_class_from_exponents(e1: ArrayLike, e2: ArrayLike) -> NDArray[np.uint8]:
    """Classify superquadrics as box-like or cylinder-like from their exponents.

    ``e2 < BOX_E2_THRESHOLD`` (0.6, closer to 0.2 than to 1.0) -> ``ShapeClass.BOX``, else
    ``ShapeClass.CYLINDER`` (a round cross-section about body z, which also covers ellipsoids and
    other shapes without a square section: their z axis is the only distinguished one).

    Args:
        e1: (...) float, north-south exponents (unused by the rule; validated and broadcast).
        e2: (...) float, east-west exponents.

    Returns:
        (...) uint8 :class:`ShapeClass` values (broadcast shape of ``e1`` and ``e2``).
    """
    e1, e2 = np.broadcast_arrays(np.asarray(e1, np.float64), np.asarray(e2, np.float64))
    if not (np.all(np.isfinite(e1)) and np.all(np.isfinite(e2))):
        raise ValueError("e1, e2: expected finite exponents")
    return np.where(e2 < BOX_E2_THRESHOLD, ShapeClass.BOX, ShapeClass.CYLINDER).astype(np.uint8)


# Superquadric exponents of the ground-truth primitives.
BOX_EXPONENTS = (0.2, 0.2)
CYLINDER_EXPONENTS = (0.2, 1.0)
DENSITY = {ShapeClass.BOX: 737.0, ShapeClass.CYLINDER: 585.0}  # kg/m³

_BOXES_CM = {
    "known": [(3.0, 7.6, 8.4), (5.6, 5.6, 5.6), (10.4, 15.0, 5.6), (9.6, 5.6, 16.0),
              (2.4, 15.0, 19.0), (12.0, 2.4, 6.0), (5.8, 6.4, 6.0), (6.4, 6.0, 2.8),
              (6.0, 6.2, 5.8)],
    "unknown": [(4.0, 10.0, 11.2), (7.0, 7.0, 7.0), (7.6, 11.0, 4.0), (7.0, 4.0, 11.6),
                (2.0, 10.0, 13.0), (9.6, 2.0, 5.0), (7.6, 8.4, 8.0), (7.6, 7.0, 3.2),
                (4.0, 4.0, 4.0)],
}
_CYLINDERS_CM = {  # (radius, height)
    "known": [(3.0, 6.0), (3.0, 10.0), (2.4, 13.0), (3.6, 20.0), (4.0, 8.0), (4.0, 4.0),
              (4.0, 12.0), (2.0, 3.0), (4.0, 15.0)],
    "unknown": [(4.4, 9.0), (4.0, 13.0), (2.0, 10.0), (2.4, 14.0), (2.0, 4.0), (3.0, 3.0),
                (4.4, 13.6), (3.0, 4.4), (3.0, 12.0)],
}
OBJECT_SETS = ("known", "unknown")


@dataclass(frozen=True)
class ObjectSpec:
    """One library object.

    Attributes:
        name: unique name, e.g. ``box_known_3``.
        shape: box or cylinder.
        extents: (3,) float64, full extents along the body x, y, z [m] (cylinder: 2r, 2r, h).
    """

    name: str
    shape: ShapeClass
    extents: tuple[float, float, float]

    @property
    def half_extents(self) -> np.ndarray:
        """(3,) float64, superquadric sizes a1 a2 a3 [m]."""
        return np.asarray(self.extents, dtype=np.float64) / 2.0

    @property
    def exponents(self) -> tuple[float, float]:
        """(e1, e2) of the ground-truth superquadric."""
        return BOX_EXPONENTS if self.shape is ShapeClass.BOX else CYLINDER_EXPONENTS

    @property
    def volume(self) -> float:
        """Volume [m³]."""
        x, y, z = self.extents
        return x * y * z if self.shape is ShapeClass.BOX else np.pi * (x / 2) ** 2 * z

    @property
    def mass(self) -> float:
        """Mass [kg] from the shape's density."""
        return DENSITY[self.shape] * self.volume


def object_library(object_set: str) -> list[ObjectSpec]:
    """The 18 objects (9 boxes, then 9 cylinders) of ``object_set`` ('known' or 'unknown')."""
    if object_set not in OBJECT_SETS:
        raise ValueError(f"object_set must be one of {OBJECT_SETS}, got {object_set!r}")
    boxes = [ObjectSpec(f"box_{object_set}_{i}", ShapeClass.BOX,
                        (x / 100.0, y / 100.0, z / 100.0))
             for i, (x, y, z) in enumerate(_BOXES_CM[object_set])]
    cylinders = [ObjectSpec(f"cylinder_{object_set}_{i}", ShapeClass.CYLINDER,
                            (2 * r / 100.0, 2 * r / 100.0, h / 100.0))
                 for i, (r, h) in enumerate(_CYLINDERS_CM[object_set])]
    return boxes + cylinders
