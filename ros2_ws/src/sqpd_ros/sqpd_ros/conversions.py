"""Message <-> numpy conversions: the one place where ROS types meet sqpd_core types.

Everything here is pure data copying (no rclpy.init needed), so it is tested by building
messages in memory.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from geometry_msgs.msg import Pose
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from sqpd_core import pointcloud2 as pc2
from sqpd_interfaces.msg import Superquadric


def superquadric_arrays(objects: Sequence[Superquadric]) -> dict[str, np.ndarray]:
    """Split Superquadric messages into arrays.

    Returns a dict of float64 arrays, base frame: ``positions`` (N, 3) [m], ``quaternions``
    (N, 4) (x, y, z, w), ``sizes`` (N, 3) [m], ``e1`` (N,), ``e2`` (N,), and ``ids`` (N,) int64.
    """
    n = len(objects)
    positions = np.empty((n, 3))
    quaternions = np.empty((n, 4))
    sizes = np.empty((n, 3))
    e = np.empty((n, 2))
    ids = np.empty(n, dtype=np.int64)
    for i, obj in enumerate(objects):
        p, q = obj.pose.position, obj.pose.orientation
        positions[i] = (p.x, p.y, p.z)
        quaternions[i] = (q.x, q.y, q.z, q.w)
        sizes[i] = obj.size
        e[i] = (obj.e1, obj.e2)
        ids[i] = obj.id
    return {"positions": positions, "quaternions": quaternions, "sizes": sizes,
            "e1": e[:, 0].copy(), "e2": e[:, 1].copy(), "ids": ids}


def pose_msg(position: np.ndarray, quaternion: np.ndarray) -> Pose:
    """Pose from a (3,) position [m] and a (4,) quaternion (x, y, z, w)."""
    msg = Pose()
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in position)
    q = msg.orientation
    q.x, q.y, q.z, q.w = (float(v) for v in quaternion)
    return msg


def superquadric_msg(obj_id: int, position: np.ndarray, quaternion: np.ndarray, size: np.ndarray,
                     e1: float, e2: float, fit_error: float = 0.0) -> Superquadric:
    """One Superquadric message; arguments as in :func:`superquadric_arrays` (one row)."""
    return Superquadric(id=int(obj_id), pose=pose_msg(position, quaternion),
                        size=np.asarray(size, dtype=np.float64), e1=float(e1), e2=float(e2),
                        fit_error=float(fit_error))


def cloud_buffer(msg: PointCloud2) -> pc2.CloudBuffer:
    """The payload of a PointCloud2 as a :class:`sqpd_core.pointcloud2.CloudBuffer`."""
    fields = tuple(pc2.FieldSpec(f.name, f.offset, f.datatype, f.count) for f in msg.fields)
    return pc2.CloudBuffer(height=msg.height, width=msg.width, fields=fields,
                           is_bigendian=msg.is_bigendian, point_step=msg.point_step,
                           row_step=msg.row_step, data=bytes(msg.data), is_dense=msg.is_dense)


def cloud_msg(buf: pc2.CloudBuffer, header: Header) -> PointCloud2:
    """A PointCloud2 carrying ``buf`` with ``header`` (frame_id = the frame of the points)."""
    msg = PointCloud2(header=header, height=buf.height, width=buf.width,
                      is_bigendian=buf.is_bigendian, point_step=buf.point_step,
                      row_step=buf.row_step, is_dense=buf.is_dense)
    msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                  for f in buf.fields]
    msg.data = buf.data
    return msg


#: The coordinate fields every cloud of the cell carries (name -> PointField datatype).
XYZ_FIELDS = {"x": pc2.FLOAT32, "y": pc2.FLOAT32, "z": pc2.FLOAT32}


class InputError(ValueError):
    """A message a node cannot use; ``kind`` names the kind of reason (it keys the node's
    refusal-log throttle), e.g. ``frame``, ``size``, ``layout``, ``fields`` or ``invalid`` for a
    PointCloud2."""

    def __init__(self, kind: str, reason: str) -> None:
        super().__init__(reason)
        self.kind = kind


def checked_cloud_buffer(msg: PointCloud2, max_points: int, wanted: Mapping[str, int]
                         ) -> pc2.CloudBuffer:
    """The wire layout of ``msg``, checked before its payload is copied: at most ``max_points``
    points, a layout that adds up, and each ``wanted`` field (name -> PointField datatype)
    present with count 1.

    Raises:
        InputError: kind ``size``, ``layout`` or ``fields``.
    """
    count = msg.height * msg.width
    if count > max_points:
        raise InputError("size", f"cloud of {msg.height} x {msg.width} = {count} points, "
                         f"more than max_points = {max_points}")
    try:
        buf = cloud_buffer(msg)
    except ValueError as err:
        raise InputError("layout", f"bad cloud layout: {err}") from None
    fields = {f.name: f for f in buf.fields}
    for name, datatype in wanted.items():
        if name not in fields:
            raise InputError("fields", f"cloud lacks field {name!r} (has {sorted(fields)})")
        if fields[name].datatype != datatype or fields[name].count != 1:
            raise InputError("fields", f"cloud field {name!r} has datatype "
                             f"{fields[name].datatype} count {fields[name].count}; expected "
                             f"{datatype} count 1")
    return buf


def decode_base_cloud(msg: PointCloud2, frame_id: str, max_points: int, *, label: bool = False
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The points (and labels) of an unorganized base-frame cloud, validated.

    For the clouds the perception nodes pass on (``/sqpd/scene_cloud``,
    ``/sqpd/segmented_cloud``): every point finite, x y z FLOAT32 count 1, with ``label`` a
    ``label`` UINT32 count 1 field too; an empty cloud (width 0) is valid and means no objects.
    The size is checked before the payload is copied.

    Returns:
        points (N, 3) float32 [m] in ``frame_id``, row-major over height x width; labels (N,)
        uint32 (0 = no object), all zero when ``label`` is False.

    Raises:
        InputError: another frame, more than ``max_points`` points, a layout that does not
            add up (point_step/row_step/offsets/data length), a missing or mistyped field, a
            non-finite coordinate.
    """
    if msg.header.frame_id != frame_id:
        raise InputError("frame", f"cloud in frame {msg.header.frame_id!r}, expected "
                         f"{frame_id!r}")
    wanted = {**XYZ_FIELDS, **({"label": pc2.UINT32} if label else {})}
    buf = checked_cloud_buffer(msg, max_points, wanted)
    count = msg.height * msg.width
    points = pc2.buffer_to_xyz(buf).reshape(-1, 3)
    bad = int(np.count_nonzero(~np.isfinite(points).all(axis=1)))
    if bad:
        raise InputError("invalid", f"{bad} of the cloud's {count} points are not finite")
    labels = (pc2.buffer_fields(buf)["label"].reshape(-1) if label
              else np.zeros(count, dtype=np.uint32))
    return points, labels
