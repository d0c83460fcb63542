"""Surface sampling of superquadrics, uniform by surface area.

Method: build the radial cube-sphere mesh of
:func:`~sqpd_core.superquadrics.mesh.superquadric_mesh` (vertices on the surface), pick a
triangle, draw a uniform point ``p`` in it and move it radially onto the surface,
``x_s = p / rho(p)`` with the gauge ``rho = f^(e1/2)``. The radial move stretches area by

    J(p) = rho(p)^-2 (n_T . u) / (n_s . u),      u = p / ||p||,

(``n_T`` the triangle's unit normal, ``n_s`` the surface normal at ``x_s``), so candidates drawn
uniformly on the mesh would have surface density proportional to ``1 / J``. Rejection sampling
removes that bias: triangle ``T`` is picked with probability proportional to ``area_T B_T`` and
its candidate is accepted with probability ``J / B_T``, which gives an exactly area-uniform result
as long as ``J <= B_T``. The bound ``B_T`` is 1.1 times the largest ``J`` at the triangle's
vertices, edge midpoints and centroid; over the whole parameter range (exponents 0.2-1.7,
aspect ratios up to 1:150) no candidate exceeded it at the default resolution, and at resolution 8
fewer than 0.03 % did, by under 2 % (such a point is accepted with probability 1, i.e. slightly
under-weighted). About 75-90 % of candidates are accepted. Unlike sampling uniform in the angular
parameters (eta, omega), nothing clusters at edges, corners or poles.
"""

import numpy as np
from numpy.typing import ArrayLike

from sqpd_core.superquadrics.functions import (
    _as_single_pose,
    surface_normal,
    surface_point_along_ray,
    validate_parameters,
)
from sqpd_core.superquadrics.mesh import superquadric_mesh


def _area_stretch(
    candidates: np.ndarray, triangle_normals: np.ndarray, size: ArrayLike, e1: ArrayLike,
    e2: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Project candidates radially onto the surface and return the area stretch J.

    Args:
        candidates: (M, 3) float64 [m], points on mesh triangles, body frame.
        triangle_normals: (M, 3) float64 [-], unit normal of each candidate's triangle.
        size: (3,) float64 [m] half-extents; e1, e2: float exponents.

    Returns:
        ``(surface_points, stretch)``: (M, 3) float64 [m] body frame, and (M,) float64 [-].
    """
    surface = surface_point_along_ray(candidates, size, e1, e2)
    normals = surface_normal(surface, size, e1, e2)
    length = np.linalg.norm(candidates, axis=-1)
    ray = candidates / length[:, None]
    ratio = np.linalg.norm(surface, axis=-1) / length
    cos_triangle = np.einsum("ij,ij->i", triangle_normals, ray)
    cos_surface = np.einsum("ij,ij->i", normals, ray)
    return surface, ratio**2 * cos_triangle / cos_surface


def _sample_body(
    size: ArrayLike, e1: ArrayLike, e2: ArrayLike, n: int, rng: np.random.Generator, resolution: int
) -> np.ndarray:
    """Area-uniform surface samples, (n, 3) float64 [m], body frame (see module docstring)."""
    vertices, faces = superquadric_mesh(size, e1, e2, resolution)
    triangles = vertices[faces]
    cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    double_area = np.linalg.norm(cross, axis=-1)
    triangle_normals = cross / double_area[:, None]
    # Per-triangle bound on J from its vertices, edge midpoints and centroid, with a margin.
    third = 1.0 / 3.0
    barycentric = np.array(
        [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5], [third] * 3]
    )
    probes = np.einsum("pk,fkd->fpd", barycentric, triangles).reshape(-1, 3)
    probe_normals = np.repeat(triangle_normals, len(barycentric), axis=0)
    _, probe_stretch = _area_stretch(probes, probe_normals, size, e1, e2)
    bound = 1.1 * np.max(probe_stretch.reshape(len(faces), -1), axis=1)
    cumulative = np.cumsum(double_area * bound)
    accepted = [np.empty((0, 3))]
    count = 0
    while count < n:
        m = max(2 * (n - count), 1024)
        chosen = np.searchsorted(cumulative, rng.random(m) * cumulative[-1], side="right")
        chosen = np.minimum(chosen, len(faces) - 1)
        r1 = np.sqrt(rng.random(m))
        r2 = rng.random(m)
        corners = triangles[chosen]
        candidates = (
            (1.0 - r1)[:, None] * corners[:, 0]
            + (r1 * (1.0 - r2))[:, None] * corners[:, 1]
            + (r1 * r2)[:, None] * corners[:, 2]
        )
        surface, stretch = _area_stretch(candidates, triangle_normals[chosen], size, e1, e2)
        keep = surface[rng.random(m) * bound[chosen] < stretch]
        accepted.append(keep)
        count += len(keep)
    return np.concatenate(accepted)[:n]


def _checked(
    size: ArrayLike,
    e1: ArrayLike,
    e2: ArrayLike,
    n: object,
    rng: object,
    resolution: object,
    pose: ArrayLike | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
    """Validate sampling arguments.

    Returns:
        ``(size, e1, e2, transform)``: float64 arrays of shapes (3,), (), () and either None or
        the pose split into rotation (3, 3) and translation (3,) [m].
    """
    size, e1, e2 = validate_parameters(size, e1, e2)
    if size.shape != (3,) or e1.ndim != 0 or e2.ndim != 0:
        raise ValueError("sampling needs size of shape (3,) and scalar exponents")
    for name, value, minimum in (("n", n, 0), ("resolution", resolution, 1)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
            raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return size, e1, e2, None if pose is None else _as_single_pose(pose)


def sample_surface(
    size: ArrayLike,
    e1: ArrayLike,
    e2: ArrayLike,
    n: int,
    rng: np.random.Generator,
    *,
    pose: ArrayLike | None = None,
    resolution: int = 32,
) -> np.ndarray:
    """Draw points on the superquadric surface, uniformly distributed by surface area.

    Args:
        size: array-like (3,) float [m], half-extents (a1, a2, a3).
        e1: float, north-south exponent in [0.2, 1.7].
        e2: float, east-west exponent in [0.2, 1.7].
        n: int >= 0, number of points.
        rng: random generator; the only source of randomness.
        pose: optional array-like (4, 4) float, SQ body frame in the base frame; if given the
            points are returned in the base frame.
        resolution: int >= 1, resolution of the proposal mesh (see
            :func:`~sqpd_core.superquadrics.mesh.superquadric_mesh`); affects speed only.

    Returns:
        (n, 3) float64 [m], surface points (f = 1 to rounding) in the body frame, or in the base
        frame if ``pose`` is given.

    Raises:
        ValueError: on invalid parameters, pose, n, rng or resolution.
    """
    size, e1, e2, transform = _checked(size, e1, e2, n, rng, resolution, pose)
    points = _sample_body(size, e1, e2, int(n), rng, int(resolution))
    if transform is None:
        return points
    rotation, translation = transform
    return points @ rotation.T + translation


def sample_surface_normals(
    size: ArrayLike,
    e1: ArrayLike,
    e2: ArrayLike,
    n: int,
    rng: np.random.Generator,
    *,
    pose: ArrayLike | None = None,
    resolution: int = 32,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw area-uniform surface points together with their outward unit normals.

    Same sampling as :func:`sample_surface` (identical points for an identically seeded
    ``rng``); normals are ``grad f / ||grad f||`` at each point.

    Args:
        size: array-like (3,) float [m], half-extents (a1, a2, a3).
        e1: float, north-south exponent in [0.2, 1.7].
        e2: float, east-west exponent in [0.2, 1.7].
        n: int >= 0, number of points.
        rng: random generator; the only source of randomness.
        pose: optional array-like (4, 4) float, SQ body frame in the base frame; if given points
            and normals are returned in the base frame.
        resolution: int >= 1, resolution of the proposal mesh; affects speed only.

    Returns:
        ``(points, normals)``: (n, 3) float64 [m] surface points and (n, 3) float64 [-] outward
        unit normals, both in the body frame, or in the base frame if ``pose`` is given.

    Raises:
        ValueError: on invalid parameters, pose, n, rng or resolution.
    """
    size, e1, e2, transform = _checked(size, e1, e2, n, rng, resolution, pose)
    points = _sample_body(size, e1, e2, int(n), rng, int(resolution))
    normals = surface_normal(points, size, e1, e2)
    if transform is None:
        return points, normals
    rotation, translation = transform
    return points @ rotation.T + translation, normals @ rotation.T
