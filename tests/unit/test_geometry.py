"""Tests for sqpd_core.geometry: SE(3) helpers and the SQPD-Net decomposition T = C U.

Independent references: ``scipy.spatial.transform.Rotation`` for quaternions, rotation vectors
and matrices; ``numpy.linalg.inv``/``numpy.cross``; swing-twist decomposition (computed from
scipy's quaternions) for the yaw of the planar frame; hand-computed matrices.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sqpd_core.geometry import (
    decompose_pose,
    invert_pose,
    is_planar_pose,
    make_pose,
    matrix_to_quat,
    planar_frame,
    planar_pose_from_state,
    planar_state,
    pose_from_pos_quat,
    pose_to_pos_quat,
    quat_normalize,
    quat_to_matrix,
    rot_z,
    se2_pose,
    skew,
    so3_exp,
    tilt_angle,
    wrap_angle,
    yaw_of,
)

N_RANDOM = 10_000
TABLE_Z = 0.243  # a non-zero table height, to catch a hard-coded 0
E3 = np.array([0.0, 0.0, 1.0])
FLIP_X = np.diag([1.0, -1.0, -1.0])  # half-turn about the body x axis
FLIP_Y = np.diag([-1.0, 1.0, -1.0])  # half-turn about the body y axis


def _random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    R = Rotation.random(n, rng=rng).as_matrix()
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = rng.uniform(-1.0, 1.0, size=(n, 3))
    T[:, 3, 3] = 1.0
    return T


def _swing(phi: float, alpha: float) -> np.ndarray:
    """Rotation by ``phi`` about the horizontal axis at heading ``alpha`` (scipy reference)."""
    return Rotation.from_rotvec(phi * np.array([np.cos(alpha), np.sin(alpha), 0.0])).as_matrix()


def _angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Absolute angular difference in [0, pi], insensitive to 2 pi wraps."""
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


def _assert_exactly_planar(C: np.ndarray, table_z: float) -> None:
    """Row 2 is exactly (0, 0, 1, table_z), the z column exactly e3, the 2x2 block a rotation."""
    batch = C.shape[:-2]
    np.testing.assert_array_equal(
        C[..., 2, :], np.broadcast_to([0.0, 0.0, 1.0, table_z], (*batch, 4))
    )
    np.testing.assert_array_equal(C[..., :3, 2], np.broadcast_to(E3, (*batch, 3)))
    np.testing.assert_array_equal(C[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (*batch, 4)))
    assert np.all(is_planar_pose(C, atol=1e-15, z=table_z))


def _rotation_angle(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).magnitude()


# --------------------------------------------------------------------------------------------
# transforms.py
# --------------------------------------------------------------------------------------------


def test_skew_is_cross_product():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, 100, 3))
    S = skew(a)
    assert S.shape == (100, 3, 3)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", S, b), np.cross(a, b), atol=1e-14)
    np.testing.assert_array_equal(S, -np.swapaxes(S, -1, -2))


def test_quat_to_matrix_matches_scipy():
    rng = np.random.default_rng(2)
    q = rng.normal(size=(N_RANDOM, 4)) * rng.uniform(0.1, 10.0, size=(N_RANDOM, 1))
    np.testing.assert_allclose(quat_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)


def test_matrix_to_quat_matches_scipy_canonical():
    rng = np.random.default_rng(3)
    rot = Rotation.random(N_RANDOM, rng=rng)
    q = matrix_to_quat(rot.as_matrix())
    np.testing.assert_allclose(q, rot.as_quat(canonical=True), atol=1e-12)
    assert np.all(q[:, 3] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15)


def test_quat_matrix_round_trip():
    rng = np.random.default_rng(4)
    q = Rotation.random(N_RANDOM, rng=rng).as_quat(canonical=True)
    np.testing.assert_allclose(matrix_to_quat(quat_to_matrix(q)), q, atol=1e-12)
    R = Rotation.random(N_RANDOM, rng=rng).as_matrix()
    np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(R)), R, atol=1e-12)


@pytest.mark.parametrize(
    "axis", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, -1, 0), (0, -1, 1), (-1, 2, 3), (-1, 0, 0)]
)
def test_matrix_to_quat_half_turns(axis):
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    R = 2.0 * np.outer(a, a) - np.eye(3)  # exact symmetric half-turn about a
    q = matrix_to_quat(R)
    np.testing.assert_allclose(q, Rotation.from_matrix(R).as_quat(canonical=True), atol=1e-14)
    assert q[3] == 0.0
    assert q[np.flatnonzero(np.abs(q[:3]) > 1e-12)[0]] > 0.0


def test_quat_normalize():
    q = quat_normalize([[0.0, 0.0, 0.0, -2.0], [1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_allclose(q, [[0.0, 0.0, 0.0, -1.0], [0.5, 0.5, 0.5, 0.5]], atol=1e-15)


def test_so3_exp_matches_scipy_random():
    rng = np.random.default_rng(5)
    axes = Rotation.random(N_RANDOM, rng=rng).apply(E3)
    rotvec = axes * rng.uniform(0.0, 3.0 * np.pi, size=(N_RANDOM, 1))
    R = so3_exp(rotvec)
    np.testing.assert_allclose(R, Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(
        np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-13
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-13)


@pytest.mark.parametrize(
    "angle",
    [0.0, 1e-300, 1e-12, 1e-8, 1e-4, np.pi - 1e-9, np.pi - 1e-6, np.pi, np.pi + 1e-9, 2 * np.pi],
)
def test_so3_exp_special_angles(angle):
    rng = np.random.default_rng(6)
    axes = Rotation.random(50, rng=rng).apply(E3)
    rotvec = angle * axes
    R = so3_exp(rotvec)
    assert np.all(np.isfinite(R))
    np.testing.assert_allclose(R, Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-14)
    if angle < 1e-7:  # first order, hand-computed: I + [r]_x, error O(angle^2)
        np.testing.assert_allclose(R, np.eye(3) + skew(rotvec), atol=1e-15)


def test_make_pose_and_invert_pose():
    rng = np.random.default_rng(7)
    T = _random_poses(rng, N_RANDOM).reshape(100, 100, 4, 4)
    Tinv = invert_pose(T)
    assert Tinv.shape == T.shape
    np.testing.assert_allclose(Tinv, np.linalg.inv(T), atol=1e-12)
    np.testing.assert_allclose(T @ Tinv, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    np.testing.assert_array_equal(Tinv[..., 3, :], np.broadcast_to([0, 0, 0, 1.0], (100, 100, 4)))
    np.testing.assert_array_equal(make_pose(T[..., :3, :3], T[..., :3, 3]), T)
    # broadcasting: one rotation, many translations
    t = rng.normal(size=(7, 3))
    P = make_pose(np.eye(3), t)
    assert P.shape == (7, 4, 4)
    np.testing.assert_array_equal(P[:, :3, 3], t)


def test_pose_pos_quat_round_trip_vs_scipy():
    rng = np.random.default_rng(8)
    rot = Rotation.random(1000, rng=rng)
    pos = rng.normal(size=(1000, 3))
    T = pose_from_pos_quat(pos, rot.as_quat())
    np.testing.assert_allclose(T[:, :3, :3], rot.as_matrix(), atol=1e-12)
    np.testing.assert_array_equal(T[:, :3, 3], pos)
    pos2, quat2 = pose_to_pos_quat(T)
    np.testing.assert_array_equal(pos2, pos)
    np.testing.assert_allclose(quat2, rot.as_quat(canonical=True), atol=1e-12)


def test_rot_z_yaw_of_vs_scipy():
    rng = np.random.default_rng(9)
    theta = rng.uniform(-10.0, 10.0, size=1000)
    Rz = rot_z(theta)
    np.testing.assert_allclose(Rz, Rotation.from_euler("z", theta[:, None]).as_matrix(), atol=1e-14)
    np.testing.assert_array_equal(Rz[:, 2, :], np.broadcast_to(E3, (1000, 3)))
    np.testing.assert_array_equal(Rz[:, :, 2], np.broadcast_to(E3, (1000, 3)))
    assert np.max(_angle_diff(yaw_of(Rz), theta)) < 1e-12
    assert rot_z(0.3).shape == (3, 3)


def test_wrap_angle():
    cases = {
        0.0: 0.0,
        np.pi: np.pi,
        -np.pi: np.pi,
        3 * np.pi: np.pi,
        -3 * np.pi: np.pi,
        2 * np.pi: 0.0,
        1.5 * np.pi: -0.5 * np.pi,
        -1.5 * np.pi: 0.5 * np.pi,
        0.25: 0.25,
        -0.25: -0.25,
    }
    got = wrap_angle(list(cases))
    np.testing.assert_allclose(got, list(cases.values()), atol=1e-12)
    assert wrap_angle(-1e-20) == -1e-20
    rng = np.random.default_rng(10)
    a = rng.uniform(-100.0, 100.0, size=N_RANDOM)
    w = wrap_angle(a)
    assert np.all((w > -np.pi) & (w <= np.pi))
    np.testing.assert_allclose(np.exp(1j * w), np.exp(1j * a), atol=1e-12)


def test_se2_pose_hand_computed():
    T = se2_pose(1.0, 2.0, np.pi / 2)
    expected = np.array(
        [[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 2.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )
    np.testing.assert_allclose(T, expected, atol=1e-15)
    assert is_planar_pose(T)
    assert se2_pose(np.zeros(5), 1.0, np.zeros((2, 1))).shape == (2, 5, 4, 4)


def test_is_planar_pose():
    rng = np.random.default_rng(11)
    x, y, th = rng.normal(size=(3, 20))
    T = se2_pose(x, y, th)
    assert np.all(is_planar_pose(T))
    lifted = T.copy()
    lifted[:, 2, 3] = TABLE_Z
    assert not np.any(is_planar_pose(lifted))
    assert np.all(is_planar_pose(lifted, z=TABLE_Z))
    assert np.all(is_planar_pose(lifted, z=None))
    tilted = make_pose(_swing(1e-3, 0.4), [0.0, 0.0, 0.0])
    assert not is_planar_pose(tilted)
    mirrored = np.diag([1.0, -1.0, 1.0, 1.0])  # z column/row fine, but a reflection
    assert not is_planar_pose(mirrored)
    bad_row = np.eye(4)
    bad_row[3, 0] = 0.1
    assert not is_planar_pose(bad_row)
    assert not is_planar_pose(np.full((4, 4), np.nan))


# --------------------------------------------------------------------------------------------
# decomposition.py
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("table_z", [0.0, TABLE_Z])
def test_decomposition_random_poses(table_z):
    rng = np.random.default_rng(12)
    T = _random_poses(rng, N_RANDOM)
    C, U = decompose_pose(T, table_z=table_z)
    assert C.shape == U.shape == T.shape
    np.testing.assert_allclose(C @ U, T, atol=1e-12)
    # C: exactly [[Rot(z, theta), (t_x, t_y, table_z)], [0, 1]]
    _assert_exactly_planar(C, table_z)
    np.testing.assert_allclose(C[:, :3, :3], rot_z(yaw_of(C[:, :3, :3])), atol=1e-15)
    np.testing.assert_array_equal(C[:, :2, 3], T[:, :2, 3])
    # U: translation (0, 0, height above the table), a rigid transform
    np.testing.assert_array_equal(U[:, :2, 3], 0.0)
    np.testing.assert_allclose(U[:, 2, 3], T[:, 2, 3] - table_z, atol=1e-15)
    np.testing.assert_array_equal(U[:, 3, :], np.broadcast_to([0, 0, 0, 1.0], (N_RANDOM, 4)))
    np.testing.assert_allclose(np.linalg.det(U[:, :3, :3]), 1.0, atol=1e-12)
    # T U^-1 = T M1 M2 = C has its z axis exactly world-up
    np.testing.assert_allclose(
        (T @ invert_pose(U))[:, :3, 2], np.broadcast_to(E3, (N_RANDOM, 3)), atol=1e-12
    )
    assert np.array_equal(planar_frame(T, table_z), C)


def test_decomposition_u_is_minimal_swing():
    """U's rotation is the tilt: angle arccos(z . z0), axis horizontal in C (no twist)."""
    rng = np.random.default_rng(13)
    T = _random_poses(rng, N_RANDOM)
    _, U = decompose_pose(T, TABLE_Z)
    z = T[:, :3, 2]
    phi_ref = np.arccos(np.clip(z @ E3, -1.0, 1.0))
    rotvec_U = Rotation.from_matrix(U[:, :3, :3]).as_rotvec()
    np.testing.assert_allclose(np.linalg.norm(rotvec_U, axis=-1), phi_ref, atol=1e-9)
    np.testing.assert_allclose(rotvec_U[:, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(tilt_angle(T[:, :3, :3]), phi_ref, atol=1e-9)
    # minimality: no other planar frame leaves a smaller rotation
    for psi in rng.uniform(-np.pi, np.pi, size=8):
        other = _rotation_angle(np.swapaxes(rot_z(psi), -1, -2) @ T[:, :3, :3])
        assert np.all(other >= phi_ref - 1e-9)


def test_planar_yaw_matches_swing_twist_reference():
    """Independent yaw: R = Twist_z(theta) Swing_horizontal, theta = 2 atan2(q_z, q_w)."""
    rng = np.random.default_rng(14)
    T = _random_poses(rng, N_RANDOM)
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
    theta_ref = 2.0 * np.arctan2(q[:, 2], q[:, 3])
    C = planar_frame(T)
    assert np.max(_angle_diff(planar_state(C)[:, 2], theta_ref)) < 1e-9


def test_decomposition_equivariance_property_iii():
    """T' = C_a T with C_a planar (eq. (3)) decomposes as C' = C_a C, U' = U."""
    rng = np.random.default_rng(15)
    T = _random_poses(rng, N_RANDOM)
    C_a = se2_pose(*rng.uniform(-2.0, 2.0, size=(2, N_RANDOM)), rng.uniform(-4, 4, N_RANDOM))
    C, U = decompose_pose(T, TABLE_Z)
    C2, U2 = decompose_pose(C_a @ T, TABLE_Z)
    np.testing.assert_allclose(C2, C_a @ C, atol=1e-9)
    np.testing.assert_allclose(U2, U, atol=1e-9)


def test_decomposition_consistency():
    """U is already canonical, and a planar pose on the table is its own planar frame."""
    rng = np.random.default_rng(16)
    T = _random_poses(rng, 1000)
    C, U = decompose_pose(T, TABLE_Z)
    C_u, U_u = decompose_pose(U)
    np.testing.assert_allclose(C_u, np.broadcast_to(np.eye(4), C_u.shape), atol=1e-12)
    np.testing.assert_allclose(U_u, U, atol=1e-12)
    C_c, U_c = decompose_pose(C, TABLE_Z)
    np.testing.assert_allclose(C_c, C, atol=1e-12)
    np.testing.assert_allclose(U_c, np.broadcast_to(np.eye(4), U_c.shape), atol=1e-12)
    # C composed with any swing + height gives back C
    swing = np.stack([_swing(p, a) for p, a in rng.uniform(0, 3.1, size=(50, 2))])
    U_new = make_pose(swing, np.stack([np.zeros(50), np.zeros(50), rng.uniform(0, 1, 50)], -1))
    C_new, U_back = decompose_pose(C[:50] @ U_new, TABLE_Z)
    np.testing.assert_allclose(C_new, C[:50], atol=1e-9)
    np.testing.assert_allclose(U_back, U_new, atol=1e-9)


NEAR_DEGENERATE = [0.0, 1e-12, 1e-9, 1e-6, np.pi - 1e-6, np.pi - 1e-9]


@pytest.mark.parametrize("phi", NEAR_DEGENERATE)
def test_near_degenerate_tilts(phi):
    rng = np.random.default_rng(17)
    n = 200
    theta0 = rng.uniform(-np.pi, np.pi, n)
    alpha = rng.uniform(-np.pi, np.pi, n)
    swing = np.stack([_swing(phi, a) for a in alpha])
    pos = rng.uniform(-1.0, 1.0, (n, 3))
    T = make_pose(rot_z(theta0) @ swing, pos)
    C, U = decompose_pose(T, TABLE_Z)
    assert np.all(np.isfinite(C)) and np.all(np.isfinite(U))
    _assert_exactly_planar(C, TABLE_Z)
    np.testing.assert_allclose(C @ U, T, atol=1e-12)
    assert np.max(_angle_diff(planar_state(C)[:, 2], theta0)) < 1e-9
    np.testing.assert_allclose(U[:, :3, :3], swing, atol=1e-9)
    np.testing.assert_allclose(U[:, 2, 3], pos[:, 2] - TABLE_Z, atol=1e-15)


def test_continuity_at_zero_tilt():
    rng = np.random.default_rng(18)
    theta0, alpha = rng.uniform(-np.pi, np.pi, 2)
    pos = rng.uniform(-1.0, 1.0, 3)
    C0, U0 = decompose_pose(make_pose(rot_z(theta0), pos), TABLE_Z)
    np.testing.assert_allclose(U0[:3, :3], np.eye(3), atol=1e-15)
    for phi in [1e-12, 1e-9, 1e-6]:
        C, U = decompose_pose(make_pose(rot_z(theta0) @ _swing(phi, alpha), pos), TABLE_Z)
        np.testing.assert_allclose(C, C0, atol=10 * phi)
        np.testing.assert_allclose(U, U0, atol=10 * phi)


def test_exactly_upside_down_convention():
    """z exactly down: half-turn about the body x axis, so R_C = R diag(1, -1, -1)."""
    rng = np.random.default_rng(19)
    n = 100
    theta0 = rng.uniform(-np.pi, np.pi, n)
    pos = rng.uniform(-1.0, 1.0, (n, 3))
    T = make_pose(rot_z(theta0) @ FLIP_X, pos)
    assert np.all(T[:, :3, 2] == [0.0, 0.0, -1.0])  # exactly degenerate, no rounding
    C, U = decompose_pose(T, TABLE_Z)
    _assert_exactly_planar(C, TABLE_Z)
    assert np.max(_angle_diff(planar_state(C)[:, 2], theta0)) < 1e-12
    np.testing.assert_allclose(U[:, :3, :3], np.broadcast_to(FLIP_X, (n, 3, 3)), atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(C[:, :3, :3]), 1.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(U[:, :3, :3]), 1.0, atol=1e-15)
    np.testing.assert_allclose(C @ U, T, atol=1e-15)
    np.testing.assert_allclose(tilt_angle(T[:, :3, :3]), np.pi, atol=0.0)
    # flipped about the body y axis instead: same rule gives yaw theta0 + pi, same U
    C_y, U_y = decompose_pose(make_pose(rot_z(theta0) @ FLIP_Y, pos), TABLE_Z)
    assert np.max(_angle_diff(planar_state(C_y)[:, 2], theta0 + np.pi)) < 1e-12
    np.testing.assert_allclose(U_y[:, :3, :3], np.broadcast_to(FLIP_X, (n, 3, 3)), atol=1e-15)
    # the reference code's -R[:, [1, 0, 2]] is our R_C @ Rot(z, pi/2) (documented relation)
    R = T[:, :3, :3]
    np.testing.assert_allclose(-R[:, :, [1, 0, 2]], C[:, :3, :3] @ rot_z(np.pi / 2), atol=1e-15)


def test_upside_down_continuity_and_equivariance():
    rng = np.random.default_rng(20)
    theta0 = rng.uniform(-np.pi, np.pi)
    pos = rng.uniform(-1.0, 1.0, 3)
    C_pi, U_pi = decompose_pose(make_pose(rot_z(theta0) @ FLIP_X, pos), TABLE_Z)
    for phi in [np.pi - 1e-6, np.pi - 1e-9, -(np.pi - 1e-9)]:  # tilts about the body x axis
        C, U = decompose_pose(make_pose(rot_z(theta0) @ _swing(phi, 0.0), pos), TABLE_Z)
        np.testing.assert_allclose(C, C_pi, atol=1e-8)
        np.testing.assert_allclose(U, U_pi, atol=1e-5)
    # property (iii) holds for the convention: C_a keeps the body frame's choice
    T = make_pose(rot_z(rng.uniform(-np.pi, np.pi, 100)) @ FLIP_X, rng.normal(size=(100, 3)))
    C_a = se2_pose(*rng.normal(size=(3, 100)))
    C, U = decompose_pose(T, TABLE_Z)
    C2, U2 = decompose_pose(C_a @ T, TABLE_Z)
    np.testing.assert_allclose(C2, C_a @ C, atol=1e-12)
    np.testing.assert_allclose(U2, U, atol=1e-12)


def test_batching_and_broadcasting():
    rng = np.random.default_rng(21)
    T = _random_poses(rng, 15).reshape(3, 5, 4, 4)
    table_z = rng.uniform(0.0, 1.0, 5)
    C, U = decompose_pose(T, table_z)
    assert C.shape == U.shape == (3, 5, 4, 4)
    np.testing.assert_allclose(C[..., 2, 3], np.broadcast_to(table_z, (3, 5)), atol=0.0)
    for i in range(3):
        for j in range(5):
            Cij, Uij = decompose_pose(T[i, j], table_z[j])
            assert Cij.shape == (4, 4)
            np.testing.assert_allclose(Cij, C[i, j], atol=1e-15)
            np.testing.assert_allclose(Uij, U[i, j], atol=1e-15)


def test_planar_state_round_trip():
    rng = np.random.default_rng(22)
    T = _random_poses(rng, 1000)
    C = planar_frame(T, TABLE_Z)
    state = planar_state(C)
    assert state.shape == (1000, 3)
    np.testing.assert_array_equal(state[:, :2], T[:, :2, 3])
    assert np.all((state[:, 2] > -np.pi) & (state[:, 2] <= np.pi))
    np.testing.assert_allclose(planar_pose_from_state(state, TABLE_Z), C, atol=1e-15)
    np.testing.assert_allclose(planar_pose_from_state([1.0, 2.0, 0.5]), se2_pose(1.0, 2.0, 0.5))


# --------------------------------------------------------------------------------------------
# input validation
# --------------------------------------------------------------------------------------------

_NAN_POSE = np.eye(4)
_NAN_POSE[0, 3] = np.nan
_INF_POSE = np.eye(4)
_INF_POSE[1, 1] = np.inf


@pytest.mark.parametrize(
    ("func", "arg"),
    [
        (skew, np.zeros(4)),
        (so3_exp, np.zeros((2, 2))),
        (so3_exp, [np.nan, 0.0, 0.0]),
        (quat_to_matrix, np.zeros(3)),
        (quat_to_matrix, np.zeros(4)),
        (quat_normalize, [0.0, 0.0, np.inf, 1.0]),
        (matrix_to_quat, np.eye(4)),
        (matrix_to_quat, 2.0 * np.eye(3)),
        (matrix_to_quat, np.diag([1.0, 1.0, -1.0])),
        (invert_pose, np.eye(3)),
        (invert_pose, _NAN_POSE),
        (invert_pose, np.diag([1.0, 1.0, 1.0, 2.0])),
        (pose_to_pos_quat, np.zeros((4, 4))),
        (rot_z, np.inf),
        (yaw_of, np.eye(4)),
        (wrap_angle, np.nan),
        (is_planar_pose, np.eye(3)),
        (tilt_angle, np.ones(3)),
        (decompose_pose, np.eye(3)),
        (decompose_pose, np.zeros((2, 4, 3))),
        (decompose_pose, _NAN_POSE),
        (decompose_pose, _INF_POSE),
        (decompose_pose, np.diag([1.0, -1.0, 1.0, 1.0])),  # reflection
        (decompose_pose, np.diag([1.1, 1.0, 1.0, 1.0])),  # not orthonormal
        (planar_frame, np.ones((4, 4))),
        (planar_state, np.eye(3)),
        (planar_state, make_pose(_swing(0.1, 0.0), np.zeros(3))),  # tilted: not planar
        (planar_pose_from_state, np.zeros(2)),
    ],
)
def test_invalid_inputs_raise(func, arg):
    with pytest.raises(ValueError):
        func(arg)


def test_invalid_second_arguments_raise():
    with pytest.raises(ValueError, match=r"expected \(\.\.\.,3\), got \(2,\)"):
        make_pose(np.eye(3), np.zeros(2))
    with pytest.raises(ValueError):
        pose_from_pos_quat(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError):
        decompose_pose(np.eye(4), table_z=np.nan)
    with pytest.raises(ValueError):
        planar_frame(np.eye(4), table_z=np.inf)
    with pytest.raises(ValueError, match=r"expected \(\.\.\.,4,4\), got \(3, 3\)"):
        decompose_pose(np.eye(3))
