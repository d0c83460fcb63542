"""Hypothesis fuzzing of the PointCloud2 decoders (issue 12, item 1): cloud_preprocessor's
``/points2`` decoder and the base-frame decoder of segmentation, recognition and live_view, fed
generated messages as a delivery would hand them over (no DDS).

A message is either refused with an ``InputError`` -- never another exception -- or decoded
into arrays of the shape and values its layout says: (H, W, 3) float32 for /points2 with at
least one finite point; (N, 3) finite float32 points and (N,) labels for a base-frame cloud.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from sqpd_ros.cloud_preprocessor import decode_cloud
from sqpd_ros.conversions import InputError, decode_base_cloud

pytestmark = pytest.mark.ros

#: Examples per decoder (the counts reported in the README).
CLOUDS = 1000
MAX_POINTS = 64
FRAME = "panda_link0"
FLOAT32, UINT32 = PointField.FLOAT32, PointField.UINT32
#: Field layouts: the good ones, and broken ones (a missing, mistyped, overlapping, counted or
#: out-of-step field).
GOOD_XYZ = [("x", 0, FLOAT32, 1), ("y", 4, FLOAT32, 1), ("z", 8, FLOAT32, 1)]
LAYOUTS = [
    GOOD_XYZ, [*GOOD_XYZ, ("label", 12, UINT32, 1)], [*GOOD_XYZ, ("rgb", 12, FLOAT32, 1)],
    GOOD_XYZ[:2], [("x", 0, FLOAT32, 1), ("y", 4, PointField.FLOAT64, 1), ("z", 12, FLOAT32, 1)],
    [("x", 0, FLOAT32, 3)], [("x", 0, FLOAT32, 1), ("y", 2, FLOAT32, 1), ("z", 8, FLOAT32, 1)],
    [*GOOD_XYZ, ("label", 12, FLOAT32, 1)], [*GOOD_XYZ, ("label", 14, UINT32, 1)],
    [("x", 0, FLOAT32, 1), ("y", 4, FLOAT32, 1), ("z", 60, FLOAT32, 1)],
]


@st.composite
def clouds(draw) -> PointCloud2:
    fields = draw(st.sampled_from(LAYOUTS))
    natural = max(o + 4 * c * (2 if t == PointField.FLOAT64 else 1) for _, o, t, c in fields)
    point_step = draw(st.one_of(st.just(natural), st.integers(0, 80)))
    height = draw(st.integers(0, 6))
    width = draw(st.integers(0, 12))
    row_step = draw(st.one_of(st.just(point_step * width), st.integers(0, 400)))
    size = min(draw(st.one_of(st.just(row_step * height), st.integers(0, 600))), 1200)
    values = draw(st.one_of(
        st.lists(st.floats(-2.0, 2.0, width=32), min_size=size // 4, max_size=size // 4),
        st.lists(st.floats(width=32, allow_nan=True, allow_infinity=True),
                 min_size=size // 4, max_size=size // 4)))
    data = np.asarray(values, dtype="<f4").tobytes() + b"\0" * (size % 4)
    msg = PointCloud2(header=Header(frame_id=draw(st.sampled_from([FRAME, FRAME, "camera"]))),
                      height=height, width=width, point_step=point_step, row_step=row_step,
                      is_bigendian=draw(st.sampled_from([False, False, True])),
                      is_dense=draw(st.booleans()))
    msg.fields = [PointField(name=n, offset=o, datatype=t, count=c) for n, o, t, c in fields]
    msg.data = data
    return msg


@settings(max_examples=CLOUDS, deadline=None, database=None)
@given(clouds())
def test_points2_decoding_refuses_or_returns_the_organized_cloud(msg: PointCloud2) -> None:
    try:
        xyz = decode_cloud(msg, MAX_POINTS)
    except InputError as err:
        assert err.kind and str(err)
        event(f"refused: {err.kind}")
        return
    event("decoded")
    assert xyz.shape == (msg.height, msg.width, 3) and xyz.dtype == np.float32
    assert 0 < msg.height * msg.width <= MAX_POINTS
    assert np.isfinite(xyz).all(axis=-1).any()


@settings(max_examples=CLOUDS, deadline=None, database=None)
@given(clouds(), st.booleans())
def test_base_cloud_decoding_refuses_or_returns_finite_points(msg: PointCloud2,
                                                              label: bool) -> None:
    try:
        points, labels = decode_base_cloud(msg, FRAME, MAX_POINTS, label=label)
    except InputError as err:
        assert err.kind and str(err)
        event(f"refused: {err.kind}")
        return
    event("decoded")
    n = msg.height * msg.width
    assert msg.header.frame_id == FRAME and n <= MAX_POINTS
    assert points.shape == (n, 3) and points.dtype == np.float32 and np.isfinite(points).all()
    assert labels.shape == (n,) and labels.dtype == np.uint32
