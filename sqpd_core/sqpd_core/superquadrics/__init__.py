"""Superquadric geometry: implicit function, radial distance, surface sampling and meshing.

All quantities are SI (m); points are in the superquadric body frame unless a ``pose``
(4x4 transform of the body frame in the base frame) is passed. See :mod:`.functions` for the
conventions and numerics.
"""

from sqpd_core.superquadrics.functions import (
    EXPONENT_MAX,
    EXPONENT_MIN,
    Superquadric,
    implicit_function,
    radial_distance,
    signed_radial_distance,
    superquadric_volume,
    surface_normal,
    surface_point_along_ray,
    validate_parameters,
)
from sqpd_core.superquadrics.mesh import superquadric_mesh
from sqpd_core.superquadrics.sampling import sample_surface, sample_surface_normals

__all__ = [
    "EXPONENT_MAX",
    "EXPONENT_MIN",
    "Superquadric",
    "implicit_function",
    "radial_distance",
    "sample_surface",
    "sample_surface_normals",
    "signed_radial_distance",
    "superquadric_mesh",
    "superquadric_volume",
    "surface_normal",
    "surface_point_along_ray",
    "validate_parameters",
]
