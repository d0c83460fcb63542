"""Message <-> numpy conversions: the one place where ROS types meet sqpd_core types.

Everything here is pure data copying (no rclpy.init needed), so it is tested by building
messages in memory.
"""

from __future__ import annotations

from collections.abc import Sequence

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
