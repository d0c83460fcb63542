"""Rotational symmetries of a superquadric, and the orientation error that ignores them.

A rotation ``S`` of the body frame is a symmetry when the rotated shape is the same shape,
``f(S^T x) = f(x)`` for the implicit function ``f`` of :mod:`.functions`. Two poses ``R`` and
``R S`` then describe the same physical object, so an orientation error should not count the
difference. The symmetries of ``f`` are:

* the three 180 deg turns about the body axes (always: ``f`` depends on ``|x|, |y|, |z|`` only);
* the 90 deg turns that exchange two body axes whose half-extents are equal, provided the
  exponents treat those axes alike: ``x <-> y`` always (both use ``e2``), ``z <-> x`` or
  ``z <-> y`` only where ``e1 == e2`` (then ``f`` is symmetric in all three coordinates);
* every turn about body z where the xy cross-section is a circle (``e2 == 1``, ``a1 == a2``: an
  upright cylinder's spin), and likewise about x or y for an ellipsoid (``e1 == e2 == 1``) whose
  other two half-extents are equal; a sphere has every rotation.

The symmetry-aware error between ``R_true`` and ``R_pred`` is the smallest geodesic angle
``min_S angle(R_true^T R_pred S)`` over the symmetries ``S``. With a continuous axis ``k`` the
minimum over the turns about ``k`` (and the 180 deg flip of ``k``, always a symmetry) is the angle
between the lines of the two ``k`` axes, ``arccos |k_true . k_pred|``.

Equal means within ``size_tol`` [m] for half-extents and ``exponent_tol`` for exponents: the
object library is on a 2 mm grid of full extents, so the default 0.5 mm separates distinct sizes.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "VERTICAL_TOL_DEG",
    "ShapeSymmetry",
    "shape_symmetry",
    "symmetric_rotation_error",
    "yaw_symmetry_order",
]

FloatArray = NDArray[np.float64]

#: A continuous symmetry axis within this of the world vertical counts as vertical [deg].
VERTICAL_TOL_DEG = 5.0


def _signed_permutations() -> FloatArray:
    """(24, 3, 3) float64: every proper rotation that maps the body axes onto body axes."""
    rotations = []
    for order in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            matrix = np.zeros((3, 3))
            matrix[range(3), order] = signs
            if np.linalg.det(matrix) > 0:
                rotations.append(matrix)
    return np.stack(rotations)


_AXIS_ROTATIONS = _signed_permutations()


@dataclass(frozen=True)
class ShapeSymmetry:
    """The symmetry group of one superquadric, in its body frame.

    Attributes:
        rotations: (G, 3, 3) float64, the finite symmetries among the axis-permuting rotations
            (identity included); with a continuous axis these are not needed and only the
            identity is kept.
        continuous_axes: the body axes (0 = x, 1 = y, 2 = z) about which every turn is a
            symmetry; two or more means a sphere (every rotation).
    """

    rotations: FloatArray
    continuous_axes: tuple[int, ...]


def shape_symmetry(size: ArrayLike, e1: float, e2: float, *, size_tol: float = 5e-4,
                   exponent_tol: float = 0.05) -> ShapeSymmetry:
    """The symmetries of the superquadric ``(size, e1, e2)`` (see the module docstring).

    Args:
        size: (3,) float64 half-extents a1 a2 a3 [m], body frame.
        e1: north-south exponent (z).
        e2: east-west exponent (xy).
        size_tol: half-extents closer than this are equal [m].
        exponent_tol: exponents closer than this are equal.
    """
    a = np.asarray(size, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"size: expected 3 positive half-extents [m], got {a}")

    def same(i: int, j: int) -> bool:
        return bool(abs(a[i] - a[j]) <= size_tol)

    round_e2 = abs(e2 - 1.0) <= exponent_tol
    ellipsoid = round_e2 and abs(e1 - 1.0) <= exponent_tol
    continuous = []
    if round_e2 and same(0, 1):
        continuous.append(2)
    if ellipsoid:
        continuous += [axis for axis, (i, j) in ((0, (1, 2)), (1, (0, 2))) if same(i, j)]
    if continuous:
        return ShapeSymmetry(np.eye(3)[None], tuple(sorted(continuous)))
    uniform_exponents = abs(e1 - e2) <= exponent_tol
    kept = []
    for rotation in _AXIS_ROTATIONS:
        source = np.argmax(np.abs(rotation), axis=1)  # new axis i comes from old axis source[i]
        sizes_kept = all(same(i, int(source[i])) for i in range(3))
        moves_z = int(source[2]) != 2
        if sizes_kept and (uniform_exponents or not moves_z):
            kept.append(rotation)
    return ShapeSymmetry(np.stack(kept), ())


def _geodesic_angle(relative: FloatArray) -> FloatArray:
    """(..., 3, 3) rotations -> (...) their rotation angles [rad] in [0, pi]."""
    cosine = (np.trace(relative, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(cosine, -1.0, 1.0))


def symmetric_rotation_error(r_true: ArrayLike, r_pred: ArrayLike,
                             symmetry: ShapeSymmetry) -> FloatArray:
    """Smallest angle [deg] between two orientations of one shape, up to its symmetries.

    Args:
        r_true: (..., 3, 3) float64 true orientations of the body frame, any common frame.
        r_pred: (..., 3, 3) float64 predicted orientations, same frame, broadcastable.
        symmetry: the shape's symmetries (:func:`shape_symmetry`).

    Returns:
        (...) float64 errors in [0, 180] deg (at most 90 deg with a continuous axis).
    """
    r_true = np.asarray(r_true, dtype=np.float64)
    r_pred = np.asarray(r_pred, dtype=np.float64)
    relative = np.swapaxes(r_true, -1, -2) @ r_pred  # R_true^T R_pred, body frame
    axes = symmetry.continuous_axes
    if len(axes) >= 2:
        return np.zeros(relative.shape[:-2])
    if axes:
        # The body axis k, seen after the relative rotation: its k-th column.
        cosine = np.abs(relative[..., axes[0], axes[0]])
        return np.degrees(np.arccos(np.clip(cosine, 0.0, 1.0)))
    candidates = relative[..., None, :, :] @ symmetry.rotations
    return np.degrees(_geodesic_angle(candidates).min(axis=-1))


def yaw_symmetry_order(rotation: ArrayLike, symmetry: ShapeSymmetry, *,
                       vertical_tol_deg: float = VERTICAL_TOL_DEG) -> int:
    """How many turns about the world vertical leave the object, as it stands, unchanged.

    Args:
        rotation: (3, 3) float64 orientation of the body frame in the base frame (z up).
        symmetry: the shape's symmetries.
        vertical_tol_deg: a continuous symmetry axis within this of vertical counts as vertical
            [deg].

    Returns:
        0 when every turn about the vertical is a symmetry (an upright round cylinder), else the
        largest n in (4, 2, 1) such that the turn by 360/n deg is one (a box resting on a face
        has n >= 2).
    """
    r = np.asarray(rotation, dtype=np.float64)
    vertical = r[2]  # the world z axis in body coordinates (R^T e_z)
    axes = symmetry.continuous_axes
    if len(axes) >= 2 or any(abs(vertical[k]) >= np.cos(np.radians(vertical_tol_deg))
                             for k in axes):
        return 0
    tolerance = np.sin(np.radians(vertical_tol_deg))
    for order in (4, 2):
        angle = 2.0 * np.pi / order
        turn = np.array([[np.cos(angle), -np.sin(angle), 0.0],
                         [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
        in_body = r.T @ turn @ r
        if axes:  # a lying round shape: a symmetry maps its axis onto itself, either way
            if 1.0 - abs(in_body[axes[0], axes[0]]) < tolerance ** 2:
                return order
        elif min(float(np.abs(in_body - s).max()) for s in symmetry.rotations) < tolerance:
            return order
    return 1
