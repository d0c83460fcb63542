"""Message <-> numpy conversions of sqpd_ros, on messages built in memory (no rclpy.init)."""

from __future__ import annotations

import numpy as np
import pytest
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from sqpd_core import pointcloud2 as pc2
from sqpd_ros.conversions import cloud_buffer, cloud_msg, superquadric_arrays, superquadric_msg


def test_superquadric_messages_round_trip_through_arrays() -> None:
    rng = np.random.default_rng(11)
    quats = rng.normal(size=(3, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    pos, sizes = rng.normal(size=(3, 3)), rng.uniform(0.01, 0.1, (3, 3))
    msgs = [superquadric_msg(7 + i, pos[i], quats[i], sizes[i], 0.2 + i / 10, 1.0, 0.001 * i)
            for i in range(3)]
    arrays = superquadric_arrays(msgs)
    np.testing.assert_array_equal(arrays["positions"], pos)
    np.testing.assert_array_equal(arrays["quaternions"], quats)
    np.testing.assert_array_equal(arrays["sizes"], sizes)
    np.testing.assert_array_equal(arrays["e1"], [0.2 + i / 10 for i in range(3)])
    np.testing.assert_array_equal(arrays["ids"], [7, 8, 9])
    assert msgs[2].fit_error == pytest.approx(0.002)


def test_pointcloud2_message_round_trip_keeps_layout_nans_and_labels() -> None:
    rng = np.random.default_rng(2)
    xyz = rng.normal(size=(4, 5, 3)).astype(np.float32)
    xyz[1, 2] = np.nan
    labels = rng.integers(0, 4, size=(4, 5)).astype(np.uint32)
    buf = pc2.xyz_to_buffer(xyz, extra_fields={"label": labels})
    header = Header(frame_id="depth_camera_link")
    msg = cloud_msg(buf, header)
    assert isinstance(msg, PointCloud2)
    assert (msg.height, msg.width, msg.is_dense, msg.header.frame_id) == (4, 5, False,
                                                                          "depth_camera_link")
    assert [(f.name, f.offset, f.datatype) for f in msg.fields][:3] == [
        ("x", 0, PointField.FLOAT32), ("y", 4, PointField.FLOAT32), ("z", 8, PointField.FLOAT32)]
    back = cloud_buffer(msg)
    assert back == buf
    np.testing.assert_array_equal(pc2.buffer_to_xyz(back), xyz)
    np.testing.assert_array_equal(pc2.buffer_fields(back)["label"], labels)
