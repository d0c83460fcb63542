"""Input features, labels and pose composition of the learned push dynamics models.

SQPD-Net (appendix C.2) sees each *ego* object ``i`` of a scene through
its planar frame ``C_i`` (``T_i = C_i U_i``, appendix B.1, ``C_i`` on the table plane):

* action (5): ``C_i^-1 p`` (3, its z = push height above the table top) and ``(cos, sin)`` of
  the push direction expressed in ``C_i``;
* objects (N columns of :data:`FEATURE_DIM`): object ``j`` as ``C_i^-1 T_j``; column ``i`` is
  ``U_i`` (the ego encoding, fed both to the ego encoder and to the scene max-pool).

Every quantity above is invariant under a planar transform ``C`` of the whole scene and push
(``T_j <- C T_j``, ``p <- C p``, ``yaw <- yaw + theta``), so a network on these features is
SE(2)-equivariant by construction. The non-equivariant ``mlp`` baseline gets the same layout in
the world frame instead (``FeatureFrame.WORLD``).

Feature column layout (float32), for object ``j`` seen from ego ``i``:

* ``[0]`` validity flag: 1 = real object, 0 = padding (all other entries 0 as well);
* ``[1:4]`` position (m): ``C_i^-1 t_j`` (object frame) or ``(x, y, z - table_z)`` (world);
* ``[4:10]`` rotation as its first two columns (body x and y axes, 6-D): continuous and
  unambiguous (Zhou et al., CVPR 2019) — unlike a quaternion, whose sign flips between ``q`` and
  ``-q`` made the authors' code see different inputs for the same pose;
* ``[10:13]`` half-extents a1 a2 a3 (m) along the *aligned* body axes;
* ``[13:15]`` exponents e1, e2.

Shape alignment (appendix C.2) canonicalises the body frame of each symmetric primitive before
encoding; it is decided on the **shape class** (:func:`shape_class_from_exponents`), not on ``|e1
- e2|`` of a noisy fit (which flips it), and the permuted half-extents always travel with the
re-labelled pose (:class:`AlignedShapes`). Predictions are mapped back to the caller's original
body frames (:meth:`AlignedShapes.restore`), so returned poses stay paired with the caller's
sizes.

Geometry is float64 numpy (poses from :mod:`sqpd_core.geometry`); only the network inputs are
converted to float32 torch tensors, after every frame change, so the invariance is exact to the
float32 rounding of the inputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from sqpd_core.data.objects import BOX_E2_THRESHOLD, ShapeClass, shape_class_from_exponents
from sqpd_core.geometry import (
    decompose_pose,
    invert_pose,
    planar_frame,
    rot_z,
    se2_pose,
    wrap_angle,
    yaw_of,
)

__all__ = [
    "ACTION_DIM",
    "BOX_E2_THRESHOLD",
    "EXPONENTS",
    "FEATURE_DIM",
    "POSE",
    "POSITION",
    "ROTATION",
    "SHAPE",
    "VALID",
    "AlignedShapes",
    "EgoBatch",
    "FeatureFrame",
    "SceneFeatures",
    "align_shapes",
    "apply_motion",
    "encode_scene",
    "motion_labels",
    "shape_class_from_exponents",
]

FEATURE_DIM = 15  # validity 1 + position 3 + rotation 6 + half-extents 3 + exponents 2
ACTION_DIM = 5  # push start 3 + (cos, sin) of the push direction
VALID = slice(0, 1)
POSITION = slice(1, 4)
ROTATION = slice(4, 10)
POSE = slice(1, 10)  # position + rotation: what the augmentation perturbs on non-ego objects
SHAPE = slice(10, 15)  # half-extents + exponents
EXPONENTS = slice(13, 15)



class FeatureFrame(StrEnum):
    """In which frame a model sees the scene."""

    OBJECT = "object"  # SQPD-Net: C_i^-1 (SE(2)-invariant features, equivariant model)
    WORLD = "world"  # the non-equivariant baseline: robot base frame, heights above the table


@dataclass(frozen=True)
class AlignedShapes:
    """Objects re-expressed in their canonical (aligned) body frames.

    Attributes:
        poses: (..., 4, 4) float64, aligned poses ``T @ [[P, 0], [0, 1]]``, base frame.
        sizes: (..., 3) float64, half-extents (m) along the aligned body axes: the original
            sizes permuted with the axes (``sizes[..., k] = original[..., perm[k]]``).
        axes: (..., 3, 3) float64, the signed permutation ``P`` (det +1): column ``k`` is the
            aligned body axis ``k`` in original body coordinates.
    """

    poses: NDArray[np.float64]
    sizes: NDArray[np.float64]
    axes: NDArray[np.float64]

    def apply(self, poses: NDArray[np.float64]) -> NDArray[np.float64]:
        """The same axis choice applied to other poses of the same objects (e.g. after a push).

        Args:
            poses: (..., 4, 4) float64, poses in the original body frames, base frame.

        Returns:
            (..., 4, 4) float64, ``poses @ [[P, 0], [0, 1]]`` in the aligned body frames.
        """
        out = np.array(poses, dtype=np.float64)
        out[..., :3, :3] = out[..., :3, :3] @ self.axes
        return out

    def restore(self, poses: NDArray[np.float64]) -> NDArray[np.float64]:
        """Inverse of :meth:`apply`: aligned-frame poses back to the original body frames.

        Args:
            poses: (..., 4, 4) float64, poses in the aligned body frames, base frame.

        Returns:
            (..., 4, 4) float64, ``poses @ [[P^T, 0], [0, 1]]``, to be paired with the original
            (unpermuted) sizes.
        """
        out = np.array(poses, dtype=np.float64)
        out[..., :3, :3] = out[..., :3, :3] @ np.swapaxes(self.axes, -1, -2)
        return out


def align_shapes(
    poses: ArrayLike, sizes: ArrayLike, shape_class: ArrayLike, push_dir: ArrayLike
) -> AlignedShapes:
    """Canonical body frames of boxes and cylinders (appendix C.2 shape alignment).

    * Box: aligned z = the body axis most aligned with world z (|dot|), signed to point up;
      aligned x = the remaining axis most aligned with the push direction (|dot|), signed to
      point along it; y = z x x. Relabelling a box's axes describes the same surface only
      together with the permuted half-extents (and for e1 = e2, which the box class assumes),
      so both are returned together.
    * Cylinder (round cross-section): the symmetry axis stays z, signed to point up; x is
      whichever of body x / y is most aligned with the push direction, signed along it.

    Only world z and the push direction are used, both of which rotate with a planar transform
    of the scene, so the choice is SE(2)-invariant. Ties (exactly equal alignments) go to the
    lower axis index.

    Args:
        poses: (..., 4, 4) float64 rigid poses of the superquadric body frames, base frame.
        sizes: (..., 3) float64 half-extents a1 a2 a3 (m) along the body axes of ``poses``.
        shape_class: (...) int :class:`ShapeClass` values.
        push_dir: (..., 2) float64 push direction (cos yaw, sin yaw), base frame.
        Batch dims broadcast.

    Returns:
        The aligned poses, permuted sizes and the axis permutation used.
    """
    T = np.asarray(poses, dtype=np.float64)
    a = np.asarray(sizes, dtype=np.float64)
    cls = np.asarray(shape_class)
    v = np.asarray(push_dir, dtype=np.float64)
    if T.shape[-2:] != (4, 4) or a.shape[-1:] != (3,) or v.shape[-1:] != (2,):
        raise ValueError(
            f"expected poses (...,4,4), sizes (...,3), push_dir (...,2); got {T.shape}, "
            f"{a.shape}, {v.shape}"
        )
    batch = np.broadcast_shapes(T.shape[:-2], a.shape[:-1], cls.shape, v.shape[:-1])
    T = np.broadcast_to(T, (*batch, 4, 4))
    a = np.broadcast_to(a, (*batch, 3))
    R = T[..., :3, :3]
    up = R[..., 2, :]  # world-z component of each body axis, (..., 3)
    along = np.einsum("...m,...mk->...k", v, R[..., :2, :])  # push-direction component
    z_idx = np.where(np.broadcast_to(cls, batch) == ShapeClass.BOX,
                     np.argmax(np.abs(up), axis=-1), 2)
    score = np.abs(along)
    np.put_along_axis(score, z_idx[..., None], -np.inf, axis=-1)
    x_idx = np.argmax(score, axis=-1)
    y_idx = 3 - x_idx - z_idx
    sign_z = np.where(np.take_along_axis(up, z_idx[..., None], -1) < 0.0, -1.0, 1.0)
    sign_x = np.where(np.take_along_axis(along, x_idx[..., None], -1) < 0.0, -1.0, 1.0)
    eye = np.eye(3)
    px, pz = sign_x * eye[x_idx], sign_z * eye[z_idx]
    P = np.stack([px, np.cross(pz, px), pz], axis=-1)
    aligned = np.array(T)
    aligned[..., :3, :3] = R @ P
    order = np.stack([x_idx, y_idx, z_idx], axis=-1)
    return AlignedShapes(aligned, np.take_along_axis(a, order, axis=-1), P)


@dataclass(frozen=True)
class EgoBatch:
    """Network inputs of B ego objects (one row per real ego), float32 torch tensors.

    Attributes:
        ego: (B, FEATURE_DIM) ego encoding (``U_i`` + shape, or the world-frame pose + shape).
        objects: (B, M, FEATURE_DIM) every object of the ego's scene in the ego's frame
            (the ego's own column included); M = padded object count.
        object_mask: (B, M) bool, True for real objects.
        action: (B, ACTION_DIM) push in the ego's frame.
    """

    ego: torch.Tensor
    objects: torch.Tensor
    object_mask: torch.Tensor
    action: torch.Tensor


@dataclass(frozen=True)
class SceneFeatures:
    """Encoded scenes: K scenes of N (padded) objects, every object as an ego.

    Attributes:
        objects: (K, N, N, FEATURE_DIM) float32; ``[k, i, j]`` = object ``j`` seen from ego
            ``i`` of scene ``k``; the diagonal ``[k, i, i]`` is ego ``i``'s own encoding.
        action: (K, N, ACTION_DIM) float32, the push of scene ``k`` seen from ego ``i``.
        mask: (K, N) bool, True for real objects (padding rows/columns are all zero).
    """

    objects: torch.Tensor
    action: torch.Tensor
    mask: torch.Tensor

    def egos(self) -> EgoBatch:
        """The real egos, row-major over (k, i), as network inputs."""
        n = self.mask.shape[1]
        ego = self.objects.diagonal(dim1=1, dim2=2).transpose(1, 2)  # (K, N, F)
        object_mask = self.mask[:, None, :].expand(-1, n, -1)
        return EgoBatch(ego[self.mask], self.objects[self.mask], object_mask[self.mask],
                        self.action[self.mask])

    def select(self, index: torch.Tensor) -> SceneFeatures:
        """Scenes ``index`` ((S,) int64) of this batch."""
        return SceneFeatures(self.objects[index], self.action[index], self.mask[index])


def _rotation_6d(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 3, 3) rotations -> (..., 6): body x axis then body y axis."""
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def encode_scene(
    poses: ArrayLike,
    sizes: ArrayLike,
    exponents: ArrayLike,
    shape_class: ArrayLike,
    push_start: ArrayLike,
    push_yaw: ArrayLike,
    table_z: ArrayLike,
    *,
    frame: FeatureFrame = FeatureFrame.OBJECT,
    mask: ArrayLike | None = None,
) -> tuple[SceneFeatures, AlignedShapes]:
    """Align and encode K scenes of N objects for every ego object at once (vectorised).

    Args:
        poses: (K, N, 4, 4) float64 object poses (superquadric body frames), base frame;
            padded entries may hold anything (they are replaced by the identity).
        sizes: (K, N, 3) float64 half-extents (m) along the body axes of ``poses``.
        exponents: (K, N, 2) float64 (e1, e2).
        shape_class: (K, N) int :class:`ShapeClass` values (decides the alignment).
        push_start: (K, 3) float64 push start point (m), base frame.
        push_yaw: (K,) float64 push direction angle (rad) about base z.
        table_z: () or (K,) float64 table top height (m), base frame.
        frame: object frame (SQPD-Net) or world frame (baseline).
        mask: optional (K, N) bool, True for real objects; default all real.

    Returns:
        features: the encoded scenes (float32 torch, see :class:`SceneFeatures`).
        aligned: (K, N) aligned poses/sizes/axes (float64), for labels and composition.
    """
    T = np.asarray(poses, dtype=np.float64)
    if T.ndim != 4 or T.shape[-2:] != (4, 4):
        raise ValueError(f"poses: expected (K, N, 4, 4), got {T.shape}")
    k, n = T.shape[:2]
    sizes = np.asarray(sizes, dtype=np.float64)
    exponents = np.asarray(exponents, dtype=np.float64)
    shape_class = np.asarray(shape_class)
    start = np.asarray(push_start, dtype=np.float64)
    yaw = np.asarray(push_yaw, dtype=np.float64)
    valid = np.ones((k, n), bool) if mask is None else np.asarray(mask, dtype=bool)
    expected = {"sizes": (sizes, (k, n, 3)), "exponents": (exponents, (k, n, 2)),
                "shape_class": (shape_class, (k, n)), "push_start": (start, (k, 3)),
                "push_yaw": (yaw, (k,)), "mask": (valid, (k, n))}
    for name, (value, shape) in expected.items():
        if value.shape != shape:
            raise ValueError(f"{name}: expected {shape}, got {value.shape}")
    table_z = np.broadcast_to(np.asarray(table_z, dtype=np.float64), (k,))

    T = np.where(valid[..., None, None], T, np.eye(4))
    sizes = np.where(valid[..., None], sizes, 1.0)
    direction = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)  # (K, 2)
    aligned = align_shapes(T, sizes, shape_class, direction[:, None, :])

    if frame is FeatureFrame.OBJECT:
        C, U = decompose_pose(aligned.poses, table_z[:, None])
        C_inv = invert_pose(C)  # (K, N, 4, 4): base -> C_i
        rel = C_inv[:, :, None] @ aligned.poses[:, None]  # (K, N, N, 4, 4): C_i^-1 T_j
        diag = np.arange(n)
        rel[:, diag, diag] = U
        position, rotation = rel[..., :3, 3], _rotation_6d(rel[..., :3, :3])
        R_inv = C_inv[..., :3, :3]
        action = np.concatenate([
            np.einsum("kiab,kb->kia", R_inv, start) + C_inv[..., :3, 3],
            np.einsum("kiab,kb->kia", R_inv[..., :2, :2], direction),
        ], axis=-1)
    else:
        lift = np.stack([np.zeros(k), np.zeros(k), table_z], axis=-1)  # (K, 3)
        position = np.broadcast_to((aligned.poses[..., :3, 3] - lift[:, None])[:, None],
                                   (k, n, n, 3))
        rotation = np.broadcast_to(_rotation_6d(aligned.poses[..., :3, :3])[:, None],
                                   (k, n, n, 6))
        action = np.broadcast_to(np.concatenate([start - lift, direction], axis=-1)[:, None],
                                 (k, n, ACTION_DIM))
    shape_entries = np.broadcast_to(
        np.concatenate([aligned.sizes, exponents], axis=-1)[:, None], (k, n, n, 5))
    columns = np.concatenate([np.ones((k, n, n, 1)), position, rotation, shape_entries],
                             axis=-1)
    pair_valid = valid[:, :, None] & valid[:, None, :]
    columns = np.where(pair_valid[..., None], columns, 0.0)
    action = np.where(valid[..., None], action, 0.0)
    features = SceneFeatures(
        objects=torch.from_numpy(columns.astype(np.float32)),
        action=torch.from_numpy(action.astype(np.float32)),
        mask=torch.from_numpy(valid.copy()),
    )
    return features, aligned


def motion_labels(
    before: ArrayLike, after: ArrayLike, frame: FeatureFrame = FeatureFrame.OBJECT
) -> NDArray[np.float64]:
    """Planar motion of objects between two poses, as the models predict it.

    Both poses must be in the *same* aligned body frame (align ``before``, then apply the same
    :class:`AlignedShapes` to ``after``), so the labels never see an axis relabelling.

    * Object frame: ``dT = T_before^-1 T_after`` in the aligned body frame:
      ``(dT[0, 3], dT[1, 3], atan2(dT[1, 0], dT[0, 0]))``.
    * World frame: the base-frame xy displacement of the origin and the change of the planar
      yaw (yaw of ``C`` of ``T = C U``), wrapped to (-pi, pi].

    Args:
        before: (..., 4, 4) float64 aligned poses before the push, base frame.
        after: (..., 4, 4) float64 aligned poses after the push, base frame.
        frame: which motion the model predicts.

    Returns:
        (..., 3) float64 ``(dx (m), dy (m), dtheta (rad))``.
    """
    before = np.asarray(before, dtype=np.float64)
    after = np.asarray(after, dtype=np.float64)
    if frame is FeatureFrame.OBJECT:
        dT = invert_pose(before) @ after
        return np.stack([dT[..., 0, 3], dT[..., 1, 3],
                         np.arctan2(dT[..., 1, 0], dT[..., 0, 0])], axis=-1)
    dxy = after[..., :2, 3] - before[..., :2, 3]
    dyaw = wrap_angle(yaw_of(planar_frame(after)[..., :3, :3])
                      - yaw_of(planar_frame(before)[..., :3, :3]))
    return np.concatenate([dxy, dyaw[..., None]], axis=-1)


def apply_motion(
    aligned: AlignedShapes, motion: ArrayLike, frame: FeatureFrame = FeatureFrame.OBJECT
) -> NDArray[np.float64]:
    """Compose predicted planar motions with the aligned poses (inverse of :func:`motion_labels`).

    * Object frame: ``T' = T_aligned @ [[Rot(z, dtheta), (dx, dy, 0)], [0, 1]]``.
    * World frame: rotate about world z through the object origin by ``dtheta`` and translate
      by ``(dx, dy, 0)``.

    Args:
        aligned: (...) aligned objects (from :func:`align_shapes` / :func:`encode_scene`).
        motion: (..., 3) float64 ``(dx (m), dy (m), dtheta (rad))``.
        frame: the frame ``motion`` is expressed in.

    Returns:
        (..., 4, 4) float64 poses after the push in the caller's *original* body frames
        (paired with the unpermuted sizes), base frame.
    """
    motion = np.asarray(motion, dtype=np.float64)
    if frame is FeatureFrame.OBJECT:
        moved = aligned.poses @ se2_pose(motion[..., 0], motion[..., 1], motion[..., 2])
    else:
        moved = np.array(aligned.poses)
        moved[..., :3, :3] = rot_z(motion[..., 2]) @ aligned.poses[..., :3, :3]
        moved[..., :2, 3] += motion[..., :2]
    return aligned.restore(moved)
