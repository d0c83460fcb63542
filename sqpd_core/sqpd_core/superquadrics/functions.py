"""Superquadric implicit function, radial distance, ray-surface points and normals.

A superquadric (SQ) with half-extents ``a = (a1, a2, a3)`` [m] along its body x, y, z axes and
shape exponents ``e1`` (north-south, z) and ``e2`` (east-west, xy) is the level set
``f(x) = 1`` of the implicit function (SQPD-Net, CoRL 2022, eq. 7/12)::

    f(x, y, z) = (|x/a1|^(2/e2) + |y/a2|^(2/e2))^(e2/e1) + |z/a3|^(2/e1)

with ``f < 1`` inside and ``f > 1`` outside. ``f`` is homogeneous: ``f(c x) = c^(2/e1) f(x)``
for ``c > 0``, so every ray from the centre meets the surface exactly once, at
``x_s = x f(x)^(-e1/2)``, and the radial distance (eq. 8, Gross & Boult) is
``d(x) = ||x|| |1 - f(x)^(-e1/2)| = ||x - x_s||``.

Numerics: the powers are never taken of ``|x_i/a_i|`` directly. With the box norm
``s = max_i |x_i/a_i|`` the point is scaled to ``q = x / (s a)`` (components in [-1, 1]), so
``g = f(q)`` lies in ``[1, 1 + 2^(e2/e1)]`` and ``f(x) = s^(2/e1) g``. The gauge
``rho = f^(e1/2) = s g^(e1/2)`` is positively homogeneous of degree 1 and the distance is
evaluated as ``(rho - 1) ||x|| / rho`` where ``||x|| / rho`` depends on the direction only. Nothing
overflows (for ``|x_i / a_i|`` below the float64 maximum) except ``f`` itself, which becomes
``inf`` only when its true value exceeds the float64 range (``s > ~1e30`` for ``e1 = 0.2``).

Conventions shared by all functions here: SI units (m); points and directions are in the SQ body
frame unless ``pose`` is given; ``pose`` is the 4x4 homogeneous transform ``T`` of the SQ body
frame in the base (world) frame, and world points are mapped into the body frame by ``T^-1``.
Arguments broadcast over leading dimensions: points ``(..., 3)``, ``size`` ``(..., 3)``,
``e1``/``e2`` ``(...)`` and ``pose`` ``(..., 4, 4)``; e.g. points ``(N, 3)`` against
``size (K, 1, 3)``, ``e1 (K, 1)`` give ``(K, N)`` results.
"""

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import beta

EXPONENT_MIN: Final[float] = 0.2
"""Smallest allowed shape exponent e1, e2 (inclusive)."""
EXPONENT_MAX: Final[float] = 1.7
"""Largest allowed shape exponent e1, e2 (inclusive)."""


@dataclass(frozen=True, eq=False)
class Superquadric:
    """Shape parameters of one superquadric, validated on construction.

    Attributes:
        size: (3,) float64 [m], half-extents (a1, a2, a3) along the body x, y, z axes; finite
            and > 0. Stored as a read-only copy.
        e1: north-south (z) shape exponent, in [EXPONENT_MIN, EXPONENT_MAX].
        e2: east-west (xy) shape exponent, in [EXPONENT_MIN, EXPONENT_MAX].

    Equality is identity (``eq=False``) because ``size`` is an array.

    Raises:
        ValueError: if ``size`` is not three finite positive numbers or an exponent is out of
            range or not a finite scalar.
    """

    size: np.ndarray
    e1: float
    e2: float

    def __post_init__(self) -> None:
        size, e1, e2 = validate_parameters(self.size, self.e1, self.e2)
        if size.shape != (3,) or e1.ndim != 0 or e2.ndim != 0:
            raise ValueError(
                f"Superquadric needs size of shape (3,) and scalar exponents, got size shape "
                f"{size.shape}, e1 shape {e1.shape}, e2 shape {e2.shape}"
            )
        size = size.copy()
        size.flags.writeable = False
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "e1", float(e1))
        object.__setattr__(self, "e2", float(e2))


def validate_parameters(
    size: ArrayLike, e1: ArrayLike, e2: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate and convert superquadric parameters.

    Args:
        size: array-like (..., 3) [m], half-extents; finite and > 0.
        e1: array-like (...), north-south exponent in [EXPONENT_MIN, EXPONENT_MAX].
        e2: array-like (...), east-west exponent in [EXPONENT_MIN, EXPONENT_MAX].

    Returns:
        ``(size, e1, e2)`` as float64 arrays of shapes (..., 3), (...), (...) (not copied when
        already float64).

    Raises:
        ValueError: naming the offending value.
    """
    size = np.asarray(size, dtype=np.float64)
    if size.ndim == 0 or size.shape[-1] != 3:
        raise ValueError(f"size must have shape (..., 3), got shape {size.shape}")
    if not np.all(np.isfinite(size)) or np.any(size <= 0.0):
        raise ValueError(f"size must be finite and > 0 [m], got {size}")
    exponents = []
    for name, value in (("e1", e1), ("e2", e2)):
        e = np.asarray(value, dtype=np.float64)
        if not np.all(np.isfinite(e)) or np.any(e < EXPONENT_MIN) or np.any(e > EXPONENT_MAX):
            raise ValueError(f"{name} must lie in [{EXPONENT_MIN}, {EXPONENT_MAX}], got {e}")
        exponents.append(e)
    return size, exponents[0], exponents[1]


def _as_points(points: ArrayLike, name: str) -> np.ndarray:
    """Convert ``points`` to a finite float64 array of shape (..., 3) or raise ValueError."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim == 0 or points.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"{name} must be finite, got non-finite values")
    return points


def _as_pose(pose: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Validate a rigid transform and split it.

    Args:
        pose: array-like (..., 4, 4) float, body frame in base frame; the rotation block must be
            orthonormal with det +1 (atol 1e-6) and the last row (0, 0, 0, 1).

    Returns:
        ``(R, t)``: rotation (..., 3, 3) and translation (..., 3) [m], float64.

    Raises:
        ValueError: if ``pose`` is not a finite rigid transform.
    """
    pose = np.asarray(pose, dtype=np.float64)
    if pose.ndim < 2 or pose.shape[-2:] != (4, 4):
        raise ValueError(f"pose must have shape (..., 4, 4), got shape {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise ValueError("pose must be finite")
    if not np.allclose(pose[..., 3, :], (0.0, 0.0, 0.0, 1.0), rtol=0.0, atol=1e-9):
        raise ValueError(f"pose last row must be (0, 0, 0, 1), got {pose[..., 3, :]}")
    rotation = pose[..., :3, :3]
    gram = np.swapaxes(rotation, -1, -2) @ rotation
    if not np.allclose(gram, np.eye(3), rtol=0.0, atol=1e-6) or np.any(
        np.linalg.det(rotation) <= 0.0
    ):
        raise ValueError("pose rotation block must be orthonormal with determinant +1")
    return rotation, pose[..., :3, 3]


def _as_single_pose(pose: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_as_pose` for exactly one (4, 4) transform: returns R (3, 3) and t (3,) [m]."""
    if np.shape(pose) != (4, 4):
        raise ValueError(f"pose must have shape (4, 4), got shape {np.shape(pose)}")
    return _as_pose(pose)


def _to_body(points: np.ndarray, pose: ArrayLike | None) -> np.ndarray:
    """Map base-frame points (..., 3) [m] into the body frame by ``pose^-1`` (identity if None)."""
    if pose is None:
        return points
    rotation, translation = _as_pose(pose)
    return ((points - translation)[..., None, :] @ rotation)[..., 0, :]


def _scaled(points: np.ndarray, size: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Box-norm scaling of body-frame points.

    Args:
        points: (..., 3) float64 [m], body frame.
        size: (..., 3) float64 [m], half-extents.

    Returns:
        ``(s, q, zero)``: box norm ``s = max_i |x_i / a_i|`` (...,) [-]; signed scaled point
        ``q = x / (s a)`` (..., 3) [-] with components in [-1, 1] (0 at the origin); boolean mask
        (...,) of points at the origin.
    """
    ratio = points / size
    s = np.max(np.abs(ratio), axis=-1)
    zero = s == 0.0
    q = ratio / np.where(zero, 1.0, s)[..., None]
    return s, q, zero


def _unit_implicit(q: np.ndarray, e1: np.ndarray | float, e2: np.ndarray | float) -> np.ndarray:
    """Implicit function of the unit-size SQ at q (..., 3) with |q_i| <= 1; returns (...,)."""
    absq = np.abs(q)
    xy = absq[..., 0] ** (2.0 / e2) + absq[..., 1] ** (2.0 / e2)
    return xy ** (e2 / e1) + absq[..., 2] ** (2.0 / e1)


def implicit_function(
    points: ArrayLike, size: ArrayLike, e1: ArrayLike, e2: ArrayLike, pose: ArrayLike | None = None
) -> np.ndarray:
    """Superquadric implicit function f (1 on the surface, < 1 inside, > 1 outside).

    Args:
        points: array-like (..., 3) float [m], query points in the body frame, or in the base
            frame if ``pose`` is given; finite.
        size: array-like (..., 3) float [m], half-extents (a1, a2, a3).
        e1: array-like (...) float, north-south exponent.
        e2: array-like (...) float, east-west exponent.
        pose: optional array-like (..., 4, 4) float, SQ body frame in the base frame.

    Returns:
        (...,) float64 [-], f at each point (broadcast shape); 0 at the centre, ``inf`` only if
        the true value exceeds the float64 range.

    Raises:
        ValueError: on invalid parameters, points or pose.
    """
    size, e1, e2 = validate_parameters(size, e1, e2)
    x = _to_body(_as_points(points, "points"), pose)
    s, q, _ = _scaled(x, size)
    with np.errstate(over="ignore"):
        return s ** (2.0 / e1) * _unit_implicit(q, e1, e2)


def signed_radial_distance(
    points: ArrayLike, size: ArrayLike, e1: ArrayLike, e2: ArrayLike, pose: ArrayLike | None = None
) -> np.ndarray:
    """Signed radial distance: ``||x - x_s||``, negative inside, ``x_s`` the surface point on the
    ray from the centre through ``x``.

    Equals ``sign(f - 1) ||x|| |1 - f(x)^(-e1/2)|`` (SQPD-Net eq. 8). At the centre the ray is
    undefined; by convention the value there is ``-min(a)``, the limit along the shortest
    principal axis (a finite value, so a cost built on it stays finite).

    Args:
        points: array-like (..., 3) float [m], query points in the body frame, or in the base
            frame if ``pose`` is given; finite.
        size: array-like (..., 3) float [m], half-extents (a1, a2, a3).
        e1: array-like (...) float, north-south exponent.
        e2: array-like (...) float, east-west exponent.
        pose: optional array-like (..., 4, 4) float, SQ body frame in the base frame.

    Returns:
        (...,) float64 [m], signed radial distance (broadcast shape).

    Raises:
        ValueError: on invalid parameters, points or pose.
    """
    size, e1, e2 = validate_parameters(size, e1, e2)
    return body_signed_radial_distance(_to_body(_as_points(points, "points"), pose), size, e1, e2)


def body_signed_radial_distance(x: np.ndarray, size: np.ndarray, e1: np.ndarray | float,
                                e2: np.ndarray | float) -> np.ndarray:
    """:func:`signed_radial_distance` of body-frame points without any input check.

    For inner loops (an optimiser's residuals) whose parameters are valid by construction;
    everything else calls :func:`signed_radial_distance`.

    Args:
        x: (..., 3) float64 [m], finite body-frame points.
        size: (..., 3) float64 [m], half-extents > 0; e1, e2: (...) float64 in [0.2, 1.7].

    Returns:
        (...,) float64 [m], signed radial distance (broadcast shape).
    """
    s, q, zero = _scaled(x, size)
    root = np.where(zero, 1.0, _unit_implicit(q, e1, e2)) ** (e1 / 2.0)
    # ||x|| / rho with rho = s * root: the centre-to-surface length along the ray.
    ray_length = np.linalg.norm(q * size, axis=-1) / root
    ray_length = np.where(zero, np.min(size, axis=-1), ray_length)
    return ray_length * (s * root - 1.0)


def radial_distance(
    points: ArrayLike, size: ArrayLike, e1: ArrayLike, e2: ArrayLike, pose: ArrayLike | None = None
) -> np.ndarray:
    """Radial distance ``||x|| |1 - f(x)^(-e1/2)|`` to the superquadric surface (eq. 8).

    The absolute value of :func:`signed_radial_distance`; ``min(a)`` at the centre.

    Args:
        points: array-like (..., 3) float [m], query points in the body frame, or in the base
            frame if ``pose`` is given; finite.
        size: array-like (..., 3) float [m], half-extents (a1, a2, a3).
        e1: array-like (...) float, north-south exponent.
        e2: array-like (...) float, east-west exponent.
        pose: optional array-like (..., 4, 4) float, SQ body frame in the base frame.

    Returns:
        (...,) float64 [m], non-negative radial distance (broadcast shape).

    Raises:
        ValueError: on invalid parameters, points or pose.
    """
    return np.abs(signed_radial_distance(points, size, e1, e2, pose))


def surface_point_along_ray(
    directions: ArrayLike,
    size: ArrayLike,
    e1: ArrayLike,
    e2: ArrayLike,
    pose: ArrayLike | None = None,
) -> np.ndarray:
    """Point where the ray from the SQ centre along each direction meets the surface.

    Closed form ``x_s = x f(x)^(-e1/2)``; this is the surface point the radial distance measures.

    Args:
        directions: array-like (..., 3) float, non-zero ray directions (any length; the unit is
            irrelevant), in the body frame, or in the base frame if ``pose`` is given (then only
            rotated into the body frame).
        size: array-like (..., 3) float [m], half-extents (a1, a2, a3).
        e1: array-like (...) float, north-south exponent.
        e2: array-like (...) float, east-west exponent.
        pose: optional array-like (..., 4, 4) float, SQ body frame in the base frame.

    Returns:
        (..., 3) float64 [m], surface points in the body frame, or in the base frame if ``pose``
        is given.

    Raises:
        ValueError: on invalid parameters or pose, or a zero or non-finite direction.
    """
    size, e1, e2 = validate_parameters(size, e1, e2)
    body_directions = _as_points(directions, "directions")
    if pose is not None:
        rotation, translation = _as_pose(pose)
        body_directions = (body_directions[..., None, :] @ rotation)[..., 0, :]
    s, q, zero = _scaled(body_directions, size)
    if np.any(zero):
        raise ValueError("directions must be non-zero")
    surface = q * size / (_unit_implicit(q, e1, e2) ** (e1 / 2.0))[..., None]
    if pose is None:
        return surface
    return (rotation @ surface[..., None])[..., 0] + translation


def surface_normal(
    points: ArrayLike, size: ArrayLike, e1: ArrayLike, e2: ArrayLike, pose: ArrayLike | None = None
) -> np.ndarray:
    """Outward unit normal of the level set of f through each point, ``grad f / ||grad f||``.

    For points on the surface this is the surface normal. Level sets are scaled copies of the
    surface (f is homogeneous), so the normal depends only on the ray through the point.

    Args:
        points: array-like (..., 3) float [m], non-zero points in the body frame, or in the base
            frame if ``pose`` is given; finite.
        size: array-like (..., 3) float [m], half-extents (a1, a2, a3).
        e1: array-like (...) float, north-south exponent.
        e2: array-like (...) float, east-west exponent.
        pose: optional array-like (..., 4, 4) float, SQ body frame in the base frame.

    Returns:
        (..., 3) float64 [-], unit normals in the body frame, or in the base frame if ``pose`` is
        given.

    Raises:
        ValueError: on invalid parameters, points or pose, or a point at the centre (where the
            normal is undefined).
    """
    size, e1, e2 = validate_parameters(size, e1, e2)
    x = _to_body(_as_points(points, "points"), pose)
    _, q, zero = _scaled(x, size)
    if np.any(zero):
        raise ValueError("surface_normal is undefined at the SQ centre")
    absq = np.abs(q)
    xy = absq[..., 0] ** (2.0 / e2) + absq[..., 1] ** (2.0 / e2)
    # d/dq_i of f(q), up to the common factor 2/e1; xy == 0 only where both xy terms vanish,
    # and there the xy components are 0 for any finite factor.
    xy_factor = np.where(xy > 0.0, xy, 1.0) ** (e2 / e1 - 1.0)
    components = (
        xy_factor * absq[..., 0] ** (2.0 / e2 - 1.0),
        xy_factor * absq[..., 1] ** (2.0 / e2 - 1.0),
        absq[..., 2] ** (2.0 / e1 - 1.0),
    )
    gradient = np.stack(np.broadcast_arrays(*components), axis=-1) * np.sign(q) / size
    normal = gradient / np.linalg.norm(gradient, axis=-1, keepdims=True)
    if pose is None:
        return normal
    rotation, _ = _as_pose(pose)
    return (rotation @ normal[..., None])[..., 0]


def superquadric_volume(size: ArrayLike, e1: ArrayLike, e2: ArrayLike) -> np.ndarray:
    """Analytic volume ``2 a1 a2 a3 e1 e2 B(e1/2 + 1, e1) B(e2/2, e2/2)`` (B: beta function).

    Args:
        size: array-like (..., 3) float [m], half-extents (a1, a2, a3).
        e1: array-like (...) float, north-south exponent.
        e2: array-like (...) float, east-west exponent.

    Returns:
        (...,) float64 [m^3], volume (a 0-d array for a single SQ).

    Raises:
        ValueError: on invalid parameters.
    """
    size, e1, e2 = validate_parameters(size, e1, e2)
    return (
        2.0 * np.prod(size, axis=-1) * e1 * e2 * beta(e1 / 2.0 + 1.0, e1) * beta(e2 / 2.0, e2 / 2.0)
    )
