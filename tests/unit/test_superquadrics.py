"""Tests of sqpd_core.superquadrics against independent references.

References used here never call the code under test: the paper's implicit function written out
naively, 1-D bisection along rays, exact ray/ellipsoid and ray/sphere intersections, KD-tree
nearest-point distances, Archimedes' hat-box theorem, the angular (eta, omega) parametrisation
integrated on a fine grid, Monte Carlo volume and the beta-function volume formula.
"""

import itertools
import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.special import beta
from scipy.stats import kstest

from sqpd_core.superquadrics import (
    EXPONENT_MAX,
    EXPONENT_MIN,
    Superquadric,
    implicit_function,
    radial_distance,
    sample_surface,
    sample_surface_normals,
    signed_radial_distance,
    superquadric_mesh,
    superquadric_volume,
    surface_normal,
    surface_point_along_ray,
    validate_parameters,
)

EXPONENT_GRID = list(itertools.product((0.2, 0.5, 1.0, 1.5, 1.7), repeat=2))


def naive_f(points, size, e1, e2):
    """The paper's eq. 7 written out directly (moderate inputs only)."""
    x, y, z = np.moveaxis(np.abs(points / size), -1, 0)
    return (x ** (2 / e2) + y ** (2 / e2)) ** (e2 / e1) + z ** (2 / e1)


def random_size(rng, low=0.01, high=0.2):
    return rng.uniform(low, high, size=3)


def random_directions(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_pose(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    pose = np.eye(4)
    pose[:3, :3] = q
    pose[:3, 3] = rng.uniform(-1.0, 1.0, size=3)
    return pose


def bisect_ray_length(direction, size, e1, e2, iterations=200):
    """Distance from the centre to the surface along a unit direction, by bisection on naive f."""
    low, high = 0.0, 2.0 * np.max(size)  # the SQ lies inside the box, |x| <= sqrt(3) max(a)
    for _ in range(iterations):
        mid = 0.5 * (low + high)
        if naive_f(mid * direction, size, e1, e2) < 1.0:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def analytic_volume(size, e1, e2):
    return 2 * np.prod(size) * e1 * e2 * beta(e1 / 2 + 1, e1) * beta(e2 / 2, e2 / 2)


def signed_power(c, e):
    return np.sign(c) * np.abs(c) ** e


def parametric_face_fractions(size, e1, e2, m=250):
    """Area fractions of the regions where |x_i / a_i| is largest, from a fine (eta, omega) grid."""
    eta = np.linspace(-np.pi / 2, np.pi / 2, m + 1)
    omega = np.linspace(-np.pi, np.pi, 2 * m + 1)
    eta, omega = np.meshgrid(eta, omega, indexing="ij")
    grid = np.stack(
        (
            size[0] * signed_power(np.cos(eta), e1) * signed_power(np.cos(omega), e2),
            size[1] * signed_power(np.cos(eta), e1) * signed_power(np.sin(omega), e2),
            size[2] * signed_power(np.sin(eta), e1),
        ),
        axis=-1,
    )
    p00, p10, p11, p01 = grid[:-1, :-1], grid[1:, :-1], grid[1:, 1:], grid[:-1, 1:]
    fractions = np.zeros(3)
    for a, b, c in ((p00, p10, p11), (p00, p11, p01)):
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=-1)
        region = np.argmax(np.abs((a + b + c) / 3 / size), axis=-1)
        fractions += np.bincount(region.ravel(), area.ravel(), minlength=3)
    return fractions / fractions.sum()


# --- implicit function and radial distance -------------------------------------------------


@pytest.mark.parametrize(("e1", "e2"), EXPONENT_GRID)
def test_surface_samples_have_f_one_and_zero_distance(e1, e2):
    rng = np.random.default_rng(1000 + int(100 * e1) * 7 + int(100 * e2))
    size = random_size(rng)
    points = sample_surface(size, e1, e2, 400, rng)
    assert points.shape == (400, 3)
    assert points.dtype == np.float64
    np.testing.assert_allclose(naive_f(points, size, e1, e2), 1.0, rtol=1e-6)
    np.testing.assert_allclose(implicit_function(points, size, e1, e2), 1.0, rtol=1e-6)
    np.testing.assert_allclose(radial_distance(points, size, e1, e2), 0.0, atol=1e-9)
    np.testing.assert_allclose(signed_radial_distance(points, size, e1, e2), 0.0, atol=1e-9)


def test_implicit_function_matches_naive_formula():
    rng = np.random.default_rng(1)
    for e1, e2 in EXPONENT_GRID:
        size = random_size(rng)
        points = rng.uniform(-0.5, 0.5, size=(200, 3))
        np.testing.assert_allclose(
            implicit_function(points, size, e1, e2), naive_f(points, size, e1, e2), rtol=1e-11
        )


@pytest.mark.parametrize(("e1", "e2"), EXPONENT_GRID)
def test_inside_outside_signs(e1, e2):
    rng = np.random.default_rng(2)
    size = random_size(rng)
    surface = surface_point_along_ray(random_directions(rng, 300), size, e1, e2)
    inside = surface * rng.uniform(0.01, 0.999, size=(300, 1))
    outside = surface * rng.uniform(1.001, 5.0, size=(300, 1))
    assert np.all(implicit_function(inside, size, e1, e2) < 1.0)
    assert np.all(implicit_function(outside, size, e1, e2) > 1.0)
    assert np.all(signed_radial_distance(inside, size, e1, e2) < 0.0)
    assert np.all(signed_radial_distance(outside, size, e1, e2) > 0.0)
    np.testing.assert_allclose(naive_f(inside, size, e1, e2) < 1.0, True)


def test_ellipsoid_distance_matches_exact_ray_intersection():
    rng = np.random.default_rng(3)
    size = random_size(rng)
    points = rng.uniform(-0.4, 0.4, size=(1000, 3))
    norm = np.linalg.norm(points, axis=1)
    unit = points / norm[:, None]
    ray_length = 1.0 / np.sqrt(np.sum((unit / size) ** 2, axis=1))
    np.testing.assert_allclose(
        signed_radial_distance(points, size, 1.0, 1.0), norm - ray_length, rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(
        surface_point_along_ray(unit, size, 1.0, 1.0), unit * ray_length[:, None], atol=1e-12
    )


@pytest.mark.parametrize(("e1", "e2"), EXPONENT_GRID)
def test_distance_matches_bisection_along_ray(e1, e2):
    rng = np.random.default_rng(4)
    size = random_size(rng)
    directions = random_directions(rng, 20)
    radii = rng.uniform(0.0, 0.5, size=20)
    points = directions * radii[:, None]
    lengths = np.array([bisect_ray_length(d, size, e1, e2) for d in directions])
    np.testing.assert_allclose(
        signed_radial_distance(points, size, e1, e2), radii - lengths, rtol=0, atol=1e-11
    )
    np.testing.assert_allclose(
        surface_point_along_ray(directions * 3.0, size, e1, e2),
        directions * lengths[:, None],
        rtol=0,
        atol=1e-11,
    )


def test_sphere_distance_is_exact():
    rng = np.random.default_rng(5)
    r = 0.073
    points = random_directions(rng, 500) * rng.uniform(1e-6, 2.0, size=(500, 1))
    norm = np.linalg.norm(points, axis=1)
    size = np.full(3, r)
    np.testing.assert_allclose(
        radial_distance(points, size, 1.0, 1.0), np.abs(norm - r), atol=1e-14
    )
    np.testing.assert_allclose(signed_radial_distance(points, size, 1.0, 1.0), norm - r, atol=1e-14)


@pytest.mark.parametrize(("e1", "e2"), [(0.2, 0.2), (0.2, 1.0), (1.0, 1.0), (1.7, 0.5), (1.7, 1.7)])
def test_radial_distance_bounds_euclidean_nearest_distance(e1, e2):
    rng = np.random.default_rng(6)
    size = np.array([0.04, 0.07, 0.1])
    vertices, faces = superquadric_mesh(size, e1, e2, 100)
    spacing = np.max(np.linalg.norm(vertices[faces] - vertices[faces[:, [1, 2, 0]]], axis=-1))
    tree = cKDTree(vertices)
    points = rng.uniform(-0.3, 0.3, size=(2000, 3))
    nearest, _ = tree.query(points)
    assert np.all(radial_distance(points, size, e1, e2) >= nearest - spacing)
    # Outside points on a principal axis: by symmetry and convexity the nearest point is on it.
    axis_points = np.concatenate([np.diag(size * s) for s in (1.5, -2.0, 4.0)])
    nearest, _ = tree.query(axis_points)
    np.testing.assert_allclose(radial_distance(axis_points, size, e1, e2), nearest, atol=1e-12)


def test_origin_convention():
    size = np.array([0.03, 0.01, 0.05])
    origin = np.zeros((2, 3))
    for e1, e2 in EXPONENT_GRID:
        np.testing.assert_array_equal(implicit_function(origin, size, e1, e2), 0.0)
        np.testing.assert_array_equal(radial_distance(origin, size, e1, e2), 0.01)
        np.testing.assert_array_equal(signed_radial_distance(origin, size, e1, e2), -0.01)
    with pytest.raises(ValueError, match="non-zero"):
        surface_point_along_ray([0.0, 0.0, 0.0], size, 1.0, 1.0)
    with pytest.raises(ValueError, match="centre"):
        surface_normal([[0.0, 0.0, 0.0]], size, 1.0, 1.0)


def test_extreme_points_are_finite_without_warnings():
    size = np.array([0.01, 0.02, 0.03])
    far = np.array([[1e30, 0.0, 0.0], [3e6, -4e6, 1e5], [0.0, 0.0, -1e300]])
    tiny = np.array([[1e-300, 0.0, 0.0], [5e-310, 1e-310, 0.0], [1e-12, 1e-12, 1e-12]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d_far = radial_distance(far, size, 0.2, 0.2)
        d_tiny = signed_radial_distance(tiny, size, 0.2, 0.2)
        f = implicit_function(far[1], size, 0.2, 0.2)
        normals = surface_normal(np.concatenate((far, tiny)), size, 0.2, 0.2)
    assert np.all(np.isfinite(d_far))
    np.testing.assert_allclose(d_far[0], 1e30 - 0.01, rtol=1e-12)
    np.testing.assert_allclose(d_far[2], 1e300 - 0.03, rtol=1e-12)
    directions = tiny / np.max(np.abs(tiny), axis=1, keepdims=True)
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    lengths = [bisect_ray_length(d, size, 0.2, 0.2) for d in directions]
    np.testing.assert_allclose(d_tiny, -np.array(lengths), rtol=1e-9)
    assert np.isfinite(f) and f > 1e60
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    with np.errstate(over="ignore"):
        assert implicit_function(far[0], size, 0.2, 0.2) == np.inf


def test_surface_normal_matches_finite_difference_gradient():
    rng = np.random.default_rng(7)
    for e1, e2 in EXPONENT_GRID:
        size = random_size(rng, 0.05, 0.2)
        points = rng.uniform(-0.2, 0.2, size=(50, 3))
        h = 1e-7
        gradient = np.stack(
            [
                (
                    naive_f(points + h * step, size, e1, e2)
                    - naive_f(points - h * step, size, e1, e2)
                )
                / (2 * h)
                for step in np.eye(3)
            ],
            axis=-1,
        )
        expected = gradient / np.linalg.norm(gradient, axis=1, keepdims=True)
        normals = surface_normal(points, size, e1, e2)
        np.testing.assert_allclose(normals, expected, atol=1e-5)
        assert np.all(np.einsum("ij,ij->i", normals, points) > 0)
    points = random_directions(rng, 100) * 0.3
    np.testing.assert_allclose(surface_normal(points, np.full(3, 0.1), 1, 1), points / 0.3)


def test_broadcasting_over_leading_dimensions():
    rng = np.random.default_rng(8)
    points = rng.uniform(-0.2, 0.2, size=(30, 3))
    sizes = rng.uniform(0.01, 0.2, size=(4, 1, 3))
    e1 = rng.uniform(EXPONENT_MIN, EXPONENT_MAX, size=(4, 1))
    e2 = rng.uniform(EXPONENT_MIN, EXPONENT_MAX, size=(4, 1))
    for function in (implicit_function, signed_radial_distance, radial_distance):
        batched = function(points, sizes, e1, e2)
        assert batched.shape == (4, 30)
        for k in range(4):
            np.testing.assert_allclose(
                batched[k], function(points, sizes[k, 0], e1[k, 0], e2[k, 0])
            )
    for function in (surface_point_along_ray, surface_normal):
        batched = function(points, sizes, e1, e2)
        assert batched.shape == (4, 30, 3)
        for k in range(4):
            np.testing.assert_allclose(
                batched[k], function(points, sizes[k, 0], e1[k, 0], e2[k, 0])
            )
    np.testing.assert_allclose(
        superquadric_volume(sizes[:, 0], e1[:, 0], e2[:, 0]),
        [analytic_volume(sizes[k, 0], e1[k, 0], e2[k, 0]) for k in range(4)],
    )


def test_pose_maps_world_points_into_body_frame():
    rng = np.random.default_rng(9)
    pose = random_pose(rng)
    size, e1, e2 = random_size(rng), 0.4, 1.3
    body = rng.uniform(-0.2, 0.2, size=(100, 3))
    world = body @ pose[:3, :3].T + pose[:3, 3]
    for function in (implicit_function, signed_radial_distance, radial_distance):
        np.testing.assert_allclose(
            function(world, size, e1, e2, pose=pose), function(body, size, e1, e2), atol=1e-12
        )
    np.testing.assert_allclose(
        surface_normal(world, size, e1, e2, pose=pose),
        surface_normal(body, size, e1, e2) @ pose[:3, :3].T,
        atol=1e-12,
    )
    directions = body @ pose[:3, :3].T
    np.testing.assert_allclose(
        surface_point_along_ray(directions, size, e1, e2, pose=pose),
        surface_point_along_ray(body, size, e1, e2) @ pose[:3, :3].T + pose[:3, 3],
        atol=1e-12,
    )
    points = sample_surface(size, e1, e2, 200, np.random.default_rng(3), pose=pose)
    expected = sample_surface(size, e1, e2, 200, np.random.default_rng(3))
    np.testing.assert_allclose(points, expected @ pose[:3, :3].T + pose[:3, 3], atol=1e-12)
    np.testing.assert_allclose(naive_f((points - pose[:3, 3]) @ pose[:3, :3], size, e1, e2), 1.0)
    points, normals = sample_surface_normals(size, e1, e2, 50, np.random.default_rng(3), pose=pose)
    np.testing.assert_allclose(normals, surface_normal(points, size, e1, e2, pose=pose), atol=1e-12)
    vertices, faces = superquadric_mesh(size, e1, e2, 6, pose=pose)
    body_vertices, body_faces = superquadric_mesh(size, e1, e2, 6)
    np.testing.assert_array_equal(faces, body_faces)
    np.testing.assert_allclose(vertices, body_vertices @ pose[:3, :3].T + pose[:3, 3], atol=1e-12)


# --- sampling ------------------------------------------------------------------------------


def test_sphere_samples_are_uniform_by_archimedes():
    r = 0.05
    points = sample_surface(np.full(3, r), 1.0, 1.0, 20000, np.random.default_rng(10))
    np.testing.assert_allclose(np.linalg.norm(points, axis=1), r, rtol=1e-12)
    for axis in range(3):
        assert kstest(points[:, axis] / r, "uniform", args=(-1.0, 2.0)).pvalue > 0.01


@pytest.mark.parametrize("resolution", [1, 2])
def test_sphere_samples_are_uniform_even_on_a_coarse_proposal_mesh(resolution):
    # Uncorrected radial projection of a resolution-1 mesh (a cube) would make the density at the
    # cube's face directions ~0.56 and at its corner directions ~1.6 times the mean.
    points = sample_surface(
        np.ones(3), 1.0, 1.0, 100000, np.random.default_rng(21), resolution=resolution
    )
    centres = np.concatenate(
        (np.eye(3), -np.eye(3), np.array(list(itertools.product((-1, 1), repeat=3))) / np.sqrt(3))
    )
    half_angle = 0.3
    cap_fraction = np.mean(points @ centres.T > np.cos(half_angle), axis=0)
    np.testing.assert_allclose(cap_fraction / ((1 - np.cos(half_angle)) / 2), 1.0, atol=0.08)
    assert kstest(points[:, 2], "uniform", args=(-1.0, 2.0)).pvalue > 0.01


def test_box_like_samples_split_over_faces_by_face_area():
    size = np.array([0.05, 0.1, 0.2])
    points = sample_surface(size, 0.2, 0.2, 60000, np.random.default_rng(11))
    scaled = np.abs(points / size)
    # The flat central parts (|x_i / a_i| > 0.99) of the three face pairs are images of congruent
    # patches of the unit shape (e1 = e2), so their areas are proportional to a_j a_k.
    flat = np.max(scaled, axis=1) > 0.99
    assert flat.mean() > 0.5
    fractions = np.bincount(np.argmax(scaled[flat], axis=1), minlength=3) / flat.sum()
    face_areas = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]])
    np.testing.assert_allclose(fractions, face_areas / face_areas.sum(), rtol=0.03)


@pytest.mark.parametrize(
    ("size", "e1", "e2"),
    [
        ((0.05, 0.1, 0.2), 0.2, 0.2),
        ((0.05, 0.1, 0.2), 1.5, 0.5),
        ((0.05, 0.1, 0.2), 0.5, 1.7),
        ((0.2, 0.2, 0.005), 1.7, 0.2),
        ((0.3, 0.01, 0.02), 1.0, 1.0),
    ],
)
def test_sample_fractions_match_parametric_area_integration(size, e1, e2):
    size = np.array(size)
    points = sample_surface(size, e1, e2, 40000, np.random.default_rng(12))
    fractions = np.bincount(np.argmax(np.abs(points / size), axis=1), minlength=3) / 40000
    np.testing.assert_allclose(fractions, parametric_face_fractions(size, e1, e2), atol=0.01)


def test_sampling_is_reproducible_and_normals_agree():
    size = np.array([0.02, 0.03, 0.04])
    first = sample_surface(size, 0.3, 1.2, 100, np.random.default_rng(13))
    again = sample_surface(size, 0.3, 1.2, 100, np.random.default_rng(13))
    np.testing.assert_array_equal(first, again)
    points, normals = sample_surface_normals(size, 0.3, 1.2, 100, np.random.default_rng(13))
    np.testing.assert_array_equal(points, first)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    np.testing.assert_allclose(normals, surface_normal(points, size, 0.3, 1.2))
    assert sample_surface(size, 0.3, 1.2, 0, np.random.default_rng(13)).shape == (0, 3)


# --- mesh ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("e1", "e2"), EXPONENT_GRID)
def test_mesh_is_closed_oriented_and_matches_volume(e1, e2):
    rng = np.random.default_rng(14)
    size = random_size(rng)
    n = 16
    vertices, faces = superquadric_mesh(size, e1, e2, n)
    assert vertices.dtype == np.float64 and faces.dtype == np.int64
    assert vertices.shape == (6 * n * n + 2, 3) and faces.shape == (12 * n * n, 3)
    assert faces.min() == 0 and faces.max() == len(vertices) - 1
    # No duplicated vertices (e.g. along seams or at poles).
    assert len(np.unique(np.round(vertices / np.max(size), 9), axis=0)) == len(vertices)
    # Consistent orientation: each directed edge once, its reverse once (watertight, manifold).
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    assert len(np.unique(directed, axis=0)) == len(directed)
    undirected, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2)
    assert len(vertices) - len(undirected) + len(faces) == 2
    triangles = vertices[faces]
    cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    assert np.min(np.linalg.norm(cross, axis=1)) > 1e-12 * np.max(size) ** 2
    # Outward: every face's normal points away from the centre (the SQ is convex for e <= 2).
    assert np.all(np.einsum("ij,ij->i", cross, triangles.mean(axis=1)) > 0)
    volume = np.einsum("ij,ij->i", triangles[:, 0], np.cross(triangles[:, 1], triangles[:, 2]))
    volume = volume.sum() / 6
    assert volume > 0
    np.testing.assert_allclose(volume, analytic_volume(size, e1, e2), rtol=0.02)
    np.testing.assert_allclose(naive_f(vertices, size, e1, e2), 1.0, rtol=1e-9)


def test_mesh_volume_converges_and_coarse_mesh_is_closed():
    size, e1, e2 = np.array([0.03, 0.05, 0.08]), 0.2, 0.2
    errors = []
    for n in (4, 8, 32):
        vertices, faces = superquadric_mesh(size, e1, e2, n)
        t = vertices[faces]
        volume = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6
        errors.append(abs(volume / analytic_volume(size, e1, e2) - 1))
    assert errors[0] > errors[1] > errors[2] and errors[2] < 2e-3
    vertices, faces = superquadric_mesh(size, e1, e2, 1)
    assert vertices.shape == (8, 3) and faces.shape == (12, 3)


def test_volume_formula_against_monte_carlo():
    rng = np.random.default_rng(15)
    np.testing.assert_allclose(superquadric_volume(np.full(3, 0.1), 1, 1), 4 / 3 * np.pi * 1e-3)
    for e1, e2 in [(0.2, 0.2), (0.5, 1.5), (1.7, 1.0)]:
        size = random_size(rng)
        box = rng.uniform(-1.0, 1.0, size=(200000, 3)) * size
        estimate = 8 * np.prod(size) * np.mean(naive_f(box, size, e1, e2) < 1.0)
        np.testing.assert_allclose(superquadric_volume(size, e1, e2), estimate, rtol=0.01)


# --- validation ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("size", "e1", "e2", "match"),
    [
        ([0.0, 0.1, 0.1], 1.0, 1.0, "size"),
        ([-0.1, 0.1, 0.1], 1.0, 1.0, "size"),
        ([np.nan, 0.1, 0.1], 1.0, 1.0, "size"),
        ([np.inf, 0.1, 0.1], 1.0, 1.0, "size"),
        ([0.1, 0.1], 1.0, 1.0, "size"),
        ([0.1, 0.1, 0.1], 0.19, 1.0, "e1"),
        ([0.1, 0.1, 0.1], 1.0, 1.71, "e2"),
        ([0.1, 0.1, 0.1], np.nan, 1.0, "e1"),
        ([0.1, 0.1, 0.1], 1.0, -1.0, "e2"),
    ],
)
def test_invalid_parameters_raise(size, e1, e2, match):
    with pytest.raises(ValueError, match=match):
        Superquadric(np.asarray(size), e1, e2)
    with pytest.raises(ValueError, match=match):
        validate_parameters(size, e1, e2)
    for call in (
        lambda: implicit_function([0.1, 0.0, 0.0], size, e1, e2),
        lambda: radial_distance([0.1, 0.0, 0.0], size, e1, e2),
        lambda: surface_point_along_ray([0.1, 0.0, 0.0], size, e1, e2),
        lambda: superquadric_mesh(size, e1, e2, 4),
        lambda: sample_surface(size, e1, e2, 4, np.random.default_rng(0)),
        lambda: superquadric_volume(size, e1, e2),
    ):
        with pytest.raises(ValueError, match=match):
            call()


def test_superquadric_dataclass_stores_validated_read_only_copy():
    source = np.array([0.1, 0.2, 0.3])
    sq = Superquadric(source, EXPONENT_MIN, EXPONENT_MAX)
    source[0] = 5.0
    assert sq.size.dtype == np.float64 and sq.size[0] == 0.1
    assert isinstance(sq.e1, float) and sq.e2 == 1.7
    with pytest.raises(ValueError):
        sq.size[0] = 1.0
    with pytest.raises(ValueError, match="shape"):
        Superquadric(np.full((2, 3), 0.1), 1.0, 1.0)
    with pytest.raises(ValueError, match="shape"):
        Superquadric(np.full(3, 0.1), [1.0, 1.0], 1.0)


def test_invalid_arguments_raise():
    size = np.full(3, 0.1)
    rng = np.random.default_rng(0)
    for resolution in (0, -3, 2.5, True, "8"):
        with pytest.raises(ValueError, match="resolution"):
            superquadric_mesh(size, 1.0, 1.0, resolution)
    for n in (-1, 1.5, None):
        with pytest.raises(ValueError, match="n must"):
            sample_surface(size, 1.0, 1.0, n, rng)
    for bad_rng in (None, 0, np.random.RandomState(0)):
        with pytest.raises(ValueError, match="rng"):
            sample_surface(size, 1.0, 1.0, 10, bad_rng)
    sheared = np.eye(4)
    sheared[0, 1] = 0.5
    flipped = np.diag([1.0, 1.0, -1.0, 1.0])
    projective = np.eye(4)
    projective[3, 0] = 1.0
    for pose in (sheared, flipped, projective, np.eye(3), np.full((4, 4), np.nan)):
        with pytest.raises(ValueError, match="pose"):
            implicit_function([0.1, 0.0, 0.0], size, 1.0, 1.0, pose=pose)
        with pytest.raises(ValueError, match="pose"):
            superquadric_mesh(size, 1.0, 1.0, 4, pose=pose)
        with pytest.raises(ValueError, match="pose"):
            sample_surface(size, 1.0, 1.0, 4, rng, pose=pose)
    with pytest.raises(ValueError, match="pose"):
        sample_surface(size, 1.0, 1.0, 4, rng, pose=np.stack([np.eye(4)] * 2))
    for points in ([0.1, 0.0], [[np.nan, 0.0, 0.0]], 1.0):
        with pytest.raises(ValueError, match="points"):
            radial_distance(points, size, 1.0, 1.0)
