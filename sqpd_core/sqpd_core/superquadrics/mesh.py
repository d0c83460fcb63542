"""Closed, outward-oriented triangle mesh of a superquadric surface.

Construction: the surface of the box ``[-a1, a1] x [-a2, a2] x [-a3, a3]`` is divided into a
regular lattice of ``resolution`` segments per axis (a "cube sphere", no poles and no seam), and
every lattice vertex is moved radially onto the superquadric by
:func:`~sqpd_core.superquadrics.functions.surface_point_along_ray`. A superquadric is star-shaped
about its centre, so this radial map is a bijection of the box surface onto the SQ surface that
keeps each triangle non-degenerate and its orientation: three lattice vertices of a face lie on
linearly independent rays, hence their images are never collinear, and the sign of
``det[p0, p1, p2]`` (outward for the box) is kept. The result is watertight with
``V = 6 n^2 + 2`` vertices and ``F = 12 n^2`` faces (Euler characteristic 2). For box-like shapes
(small exponents) the vertices stay evenly spread over the flat faces.
"""

import numpy as np
from numpy.typing import ArrayLike

from sqpd_core.superquadrics.functions import (
    _as_single_pose,
    surface_point_along_ray,
    validate_parameters,
)


def _box_lattice(resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Boundary of the regular lattice on the cube [-1, 1]^3, as quads.

    Args:
        resolution: segments per cube edge, >= 1.

    Returns:
        ``(points, quads)``: vertices (6 n^2 + 2, 3) float64 [-] on the cube surface, and
        (6 n^2, 4) int64 vertex indices per quad, counter-clockwise seen from outside.
    """
    n = resolution
    ticks = np.linspace(-1.0, 1.0, n + 1)
    grid = np.stack(np.meshgrid(ticks, ticks, ticks, indexing="ij"), axis=-1)
    ijk = np.indices((n + 1, n + 1, n + 1))
    on_boundary = np.any((ijk == 0) | (ijk == n), axis=0)
    index = np.full((n + 1, n + 1, n + 1), -1, dtype=np.int64)
    index[on_boundary] = np.arange(np.count_nonzero(on_boundary))
    quads = []
    for axis in range(3):
        # (axis, u, v) is a cyclic permutation of (x, y, z), so e_u x e_v = e_axis.
        cyclic = np.moveaxis(index, (axis, (axis + 1) % 3, (axis + 2) % 3), (0, 1, 2))
        for layer, outward in ((n, True), (0, False)):
            face = cyclic[layer]
            corners = np.stack(
                (face[:-1, :-1], face[1:, :-1], face[1:, 1:], face[:-1, 1:]), axis=-1
            ).reshape(-1, 4)
            quads.append(corners if outward else corners[:, ::-1])
    return grid[on_boundary], np.concatenate(quads)


def superquadric_mesh(
    size: ArrayLike, e1: ArrayLike, e2: ArrayLike, resolution: int, pose: ArrayLike | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of a superquadric surface (closed, watertight, outward normals).

    Every vertex lies on the surface (``f = 1`` to rounding); each lattice quad is split along its
    shorter diagonal. Faces are counter-clockwise seen from outside, so ``(v1 - v0) x (v2 - v0)``
    points outward and the signed volume is positive.

    Args:
        size: array-like (3,) float [m], half-extents (a1, a2, a3).
        e1: float, north-south exponent in [0.2, 1.7].
        e2: float, east-west exponent in [0.2, 1.7].
        resolution: int >= 1, lattice segments along each axis of the bounding box; gives
            ``6 resolution^2 + 2`` vertices and ``12 resolution^2`` faces.
        pose: optional array-like (4, 4) float, SQ body frame in the base frame; if given the
            vertices are returned in the base frame.

    Returns:
        ``(vertices, faces)``: vertices (V, 3) float64 [m] in the body frame (base frame if
        ``pose`` is given), faces (F, 3) int64 indices into ``vertices``.

    Raises:
        ValueError: on invalid parameters or pose, or a resolution that is not an int >= 1.
    """
    size, e1, e2 = validate_parameters(size, e1, e2)
    if size.shape != (3,) or e1.ndim != 0 or e2.ndim != 0:
        raise ValueError("superquadric_mesh needs size of shape (3,) and scalar exponents")
    if isinstance(resolution, bool) or not isinstance(resolution, int | np.integer):
        raise ValueError(f"resolution must be an int, got {resolution!r}")
    if resolution < 1:
        raise ValueError(f"resolution must be >= 1, got {resolution}")
    transform = None if pose is None else _as_single_pose(pose)
    cube, quads = _box_lattice(int(resolution))
    vertices = surface_point_along_ray(cube * size, size, e1, e2)
    corner = vertices[quads]
    diagonal_02 = np.linalg.norm(corner[:, 2] - corner[:, 0], axis=-1)
    diagonal_13 = np.linalg.norm(corner[:, 3] - corner[:, 1], axis=-1)
    split_02 = (diagonal_02 <= diagonal_13)[:, None]
    first = np.where(split_02, quads[:, [0, 1, 2]], quads[:, [0, 1, 3]])
    second = np.where(split_02, quads[:, [0, 2, 3]], quads[:, [1, 2, 3]])
    faces = np.concatenate((first, second)).astype(np.int64)
    if transform is None:
        return vertices, faces
    rotation, translation = transform
    return vertices @ rotation.T + translation, faces
