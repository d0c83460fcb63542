"""Multi-step push rollouts and the validation of PredictPush requests.

A request is K action sequences of H pushes each, applied to one initial scene of N objects.
Actions come as a flat float array of K*H rows with 4 numbers each (the sqpd_interfaces
PredictPush contract), in one of two frames:

- ``ABSOLUTE``: start x, y, z [m, base frame], yaw [rad, base frame].
- ``OBJECT_RELATIVE``: object index, yaw [rad, base frame], height above the table [m], standoff
  [m]. The push starts ``standoff`` behind the object's centre along the push direction, i.e. at
  centre_xy − standoff · (cos yaw, sin yaw), at height table_z + height. The centre is that of the
  *predicted* object at that step, so a sequence can keep pushing an object that has moved.

The compute a request asks for is measured in object-steps, K*H*N (one object of one sequence
advanced by one push). :func:`parse_request` refuses a request above a budget of them, and
:func:`split_request` cuts an accepted one into slices of whole sequences (sequences are
independent), so a server can interleave the slices of several requests.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from sqpd_core.dynamics.interface import DynamicsModel, ObjectSet, PushBatch
from sqpd_core.geometry import pose_from_pos_quat, pose_to_pos_quat

E_RANGE = (0.2, 1.7)  # admissible superquadric exponents (appendix C.1)
QUAT_NORM_TOL = 1e-3  # |‖q‖ − 1| above this is rejected rather than silently renormalised


class ActionFrame(IntEnum):
    """How the 4 numbers of an action row are read (values match PredictPush constants)."""

    ABSOLUTE = 0
    OBJECT_RELATIVE = 1


class RequestError(ValueError):
    """A PredictPush request that cannot be answered; the message says which field and why."""


@dataclass(frozen=True)
class PredictRequest:
    """A validated prediction request.

    Attributes:
        objects: the initial scene (N objects, base frame).
        actions: (K, H, 4) float64, action rows in ``frame``.
        frame: how to read ``actions``.
    """

    objects: ObjectSet
    actions: np.ndarray
    frame: ActionFrame

    @property
    def num_sequences(self) -> int:
        return int(self.actions.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.actions.shape[1])

    @property
    def work(self) -> int:
        """K*H*N: object-steps this request asks the model for."""
        return self.num_sequences * self.horizon * self.objects.num_objects


def parse_request(
    positions: np.ndarray,
    quaternions: np.ndarray,
    sizes: np.ndarray,
    e1: np.ndarray,
    e2: np.ndarray,
    action_frame: int,
    horizon: int,
    actions: np.ndarray,
    *,
    table_z: float,
    max_objects: int,
    max_rows: int,
    max_work: int | None = None,
) -> PredictRequest:
    """Validate the fields of a PredictPush request and build a :class:`PredictRequest`.

    Args:
        positions: (N, 3) float64, object positions [m], base frame.
        quaternions: (N, 4) float64, object orientations (x, y, z, w), base frame; must be unit.
        sizes: (N, 3) float64, half-extents [m], > 0.
        e1, e2: (N,) float64, shape exponents in [0.2, 1.7].
        action_frame: 0 = ABSOLUTE, 1 = OBJECT_RELATIVE.
        horizon: H >= 1 pushes per sequence; 0 means 1.
        actions: (K*H*4,) float64, flat action rows.
        table_z: table top height of the scene, base frame [m] (the server's cell geometry).
        max_objects: largest N accepted.
        max_rows: largest K*H accepted (bounds memory and compute per call).
        max_work: the compute budget: largest K*H*N (object-steps) accepted; None = no budget.

    Raises:
        RequestError: with a message naming the offending field and value.
    """
    n = len(positions)
    if n == 0:
        raise RequestError("objects: the scene is empty; send at least one object")
    if n > max_objects:
        raise RequestError(f"objects: {n} objects exceed the limit of {max_objects}")
    norms = _check_objects(positions, quaternions, sizes, e1, e2)
    frame, table = _parse_actions(action_frame, horizon, actions, n, max_rows)
    poses = pose_from_pos_quat(positions, quaternions / norms[:, None])
    objects = ObjectSet(poses=poses, sizes=sizes.astype(np.float64), e1=e1.astype(np.float64),
                        e2=e2.astype(np.float64), table_z=float(table_z))
    request = PredictRequest(objects=objects, actions=table, frame=frame)
    if max_work is not None and request.work > max_work:
        raise RequestError(
            f"K*H*N = {request.num_sequences}*{request.horizon}*{n} = {request.work} "
            f"object-steps exceed the compute budget max_work = {max_work}; send fewer "
            "sequences per request")
    return request


def _check_objects(
    positions: np.ndarray, quaternions: np.ndarray, sizes: np.ndarray, e1: np.ndarray,
    e2: np.ndarray,
) -> np.ndarray:
    """Check the N >= 1 objects' fields (shapes as in :func:`parse_request`); returns the
    (N,) float64 quaternion norms. Raises RequestError naming the first bad field."""
    n = len(positions)
    fields = {"pose.position": positions, "pose.orientation": quaternions, "size": sizes,
              "e1": e1, "e2": e2}
    for name, values in fields.items():
        bad = ~np.isfinite(values).reshape(n, -1).all(axis=1)
        if bad.any():
            raise RequestError(f"objects[{int(np.argmax(bad))}].{name} is not finite")
    norms = np.linalg.norm(quaternions, axis=1)
    bad = np.abs(norms - 1.0) > QUAT_NORM_TOL
    if bad.any():
        i = int(np.argmax(bad))
        raise RequestError(
            f"objects[{i}].pose.orientation has norm {norms[i]:.6g}; a unit quaternion is required"
        )
    bad = (sizes <= 0).any(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise RequestError(f"objects[{i}].size {sizes[i].tolist()} must be > 0 [m]")
    for name, values in (("e1", e1), ("e2", e2)):
        bad = (values < E_RANGE[0]) | (values > E_RANGE[1])
        if bad.any():
            i = int(np.argmax(bad))
            raise RequestError(
                f"objects[{i}].{name} = {values[i]:.6g} is outside [{E_RANGE[0]}, {E_RANGE[1]}]"
            )
    return norms


def _parse_actions(
    action_frame: int, horizon: int, actions: np.ndarray, n: int, max_rows: int
) -> tuple[ActionFrame, np.ndarray]:
    """The frame and the (K, H, 4) float64 action rows of a request with ``n`` objects
    (arguments as in :func:`parse_request`). Raises RequestError naming the first bad row."""
    try:
        frame = ActionFrame(action_frame)
    except ValueError:
        raise RequestError(
            f"action_frame = {action_frame}; expected ABSOLUTE (0) or OBJECT_RELATIVE (1)"
        ) from None
    h = max(int(horizon), 1)
    if actions.size == 0:
        raise RequestError("actions is empty; send K*H rows of 4 numbers")
    if actions.size % (4 * h):
        raise RequestError(
            f"actions has {actions.size} numbers, not a multiple of 4*horizon = {4 * h}"
        )
    rows = actions.size // 4
    if rows > max_rows:
        raise RequestError(f"K*H = {rows} action rows exceed the limit of {max_rows}")
    table = actions.reshape(rows // h, h, 4).astype(np.float64)
    bad = ~np.isfinite(table).reshape(rows, 4).all(axis=1)
    if bad.any():
        raise RequestError(f"actions row {int(np.argmax(bad))} is not finite")
    if frame is ActionFrame.OBJECT_RELATIVE:
        index = table[..., 0].reshape(-1)
        bad = (index != np.round(index)) | (index < 0) | (index >= n)
        if bad.any():
            r = int(np.argmax(bad))
            raise RequestError(
                f"actions row {r}: object index {index[r]:.6g} is not one of 0..{n - 1}"
            )
        bad = (table[..., 2:] < 0).reshape(rows, 2).any(axis=1)
        if bad.any():
            raise RequestError(
                f"actions row {int(np.argmax(bad))}: height and standoff must be >= 0 [m]"
            )
    return frame, table


def split_request(request: PredictRequest, slice_work: int) -> list[PredictRequest]:
    """Cut ``request`` into consecutive slices of whole sequences, each of at most
    ``slice_work`` object-steps (at least one sequence per slice, however long).

    The rollouts of the slices, concatenated along K in order, are the rollout of ``request``
    (sequences do not interact; a batched backend may differ in the last bits of float
    rounding with the batch size).
    """
    if slice_work < 1:
        raise ValueError(f"slice_work must be >= 1, got {slice_work}")
    per_sequence = request.horizon * request.objects.num_objects
    step = max(1, slice_work // per_sequence)
    return [PredictRequest(objects=request.objects, actions=request.actions[k:k + step],
                           frame=request.frame)
            for k in range(0, request.num_sequences, step)]


def resolve_pushes(
    rows: np.ndarray, frame: ActionFrame, poses: np.ndarray, table_z: float
) -> PushBatch:
    """Turn one step's action rows into absolute pushes.

    Args:
        rows: (K, 4) float64, action rows of one step in ``frame``.
        frame: how to read the rows.
        poses: (K, N, 4, 4) float64, the (predicted) object poses at this step, base frame.
        table_z: height of the table top in the base frame [m].

    Returns:
        The K pushes, base frame.
    """
    if frame is ActionFrame.ABSOLUTE:
        return PushBatch(start=rows[:, :3].copy(), yaw=rows[:, 3].copy())
    index = rows[:, 0].astype(np.int64)
    yaw, height, standoff = rows[:, 1], rows[:, 2], rows[:, 3]
    centre = poses[np.arange(len(rows)), index, :2, 3]
    direction = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    start = np.concatenate(
        [centre - standoff[:, None] * direction, (table_z + height)[:, None]], axis=1
    )
    return PushBatch(start=start, yaw=yaw.copy())


def rollout(model: DynamicsModel, request: PredictRequest) -> np.ndarray:
    """Apply every action sequence of ``request`` to its initial scene with ``model``.

    All K sequences advance together: one ``model.predict`` call per step, batched over K.

    Returns:
        (K, H, N, 4, 4) float64, object poses after each step, base frame.
    """
    k, h = request.num_sequences, request.horizon
    poses = np.broadcast_to(request.objects.poses, (k, *request.objects.poses.shape)).copy()
    out = np.empty((k, h, *request.objects.poses.shape))
    for step in range(h):
        push = resolve_pushes(request.actions[:, step], request.frame, poses,
                              request.objects.table_z)
        poses = model.predict(poses, request.objects, push)
        out[:, step] = poses
    return out


def flat_poses(poses: np.ndarray) -> np.ndarray:
    """(..., 4, 4) poses -> (..., 7) float64 rows x y z qx qy qz qw (the PredictPush layout)."""
    position, quaternion = pose_to_pos_quat(poses)
    return np.concatenate([position, quaternion], axis=-1)
