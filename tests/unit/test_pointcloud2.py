"""Tests for sqpd_core.pointcloud2: the pure-numpy sensor_msgs/PointCloud2 codec.

Independent references are byte strings built with the ``struct`` module.
"""

from __future__ import annotations

import array
import struct

import numpy as np
import pytest

from sqpd_core.pointcloud2 import (
    FLOAT32,
    FLOAT64,
    INT8,
    INT16,
    UINT8,
    UINT16,
    UINT32,
    CloudBuffer,
    FieldSpec,
    buffer_fields,
    buffer_to_structured,
    buffer_to_xyz,
    xyz_to_buffer,
)

XYZ_FIELDS = (FieldSpec("x", 0, FLOAT32), FieldSpec("y", 4, FLOAT32), FieldSpec("z", 8, FLOAT32))
KINECT_HEIGHT, KINECT_WIDTH = 288, 320  # NFOV 2x2-binned depth mode


def _random_points(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.uniform(-2.0, 2.0, size=(*shape, 3)).astype(np.float32)


def _xyz_cloud(
    data: bytes, height: int, width: int, point_step: int, row_step: int | None = None
) -> CloudBuffer:
    return CloudBuffer(
        height=height,
        width=width,
        fields=XYZ_FIELDS,
        is_bigendian=False,
        point_step=point_step,
        row_step=width * point_step if row_step is None else row_step,
        data=data,
        is_dense=True,
    )


# --------------------------------------------------------------------------- round trips


def test_round_trip_unorganized() -> None:
    rng = np.random.default_rng(0)
    points = _random_points(rng, (57,))
    buf = xyz_to_buffer(points)
    assert (buf.height, buf.width) == (1, 57)
    assert buf.point_step == 16
    assert buf.row_step == 57 * 16
    assert buf.fields == XYZ_FIELDS
    assert not buf.is_bigendian
    assert buf.is_dense
    xyz = buffer_to_xyz(buf)
    assert xyz.shape == (1, 57, 3)
    assert xyz.dtype == np.float32
    np.testing.assert_array_equal(xyz[0], points)
    np.testing.assert_array_equal(buffer_to_xyz(buf, skip_nans=True), points)


def test_round_trip_float64_input_is_cast_to_float32() -> None:
    rng = np.random.default_rng(1)
    points = rng.uniform(-1.0, 1.0, size=(10, 3))
    xyz = buffer_to_xyz(xyz_to_buffer(points), skip_nans=True)
    assert xyz.dtype == np.float32
    np.testing.assert_array_equal(xyz, points.astype(np.float32))


def test_round_trip_organized_with_nans() -> None:
    rng = np.random.default_rng(2)
    points = _random_points(rng, (6, 9))
    invalid = rng.random((6, 9)) < 0.3
    points[invalid] = np.nan
    buf = xyz_to_buffer(points)
    assert (buf.height, buf.width) == (6, 9)
    assert buf.row_step == 9 * 16
    assert not buf.is_dense
    xyz = buffer_to_xyz(buf)
    assert xyz.shape == (6, 9, 3)
    np.testing.assert_array_equal(xyz, points)  # NaNs compare equal here
    np.testing.assert_array_equal(np.isnan(xyz).any(axis=-1), invalid)


def test_organized_shape_reshapes_flat_points() -> None:
    rng = np.random.default_rng(3)
    points = _random_points(rng, (12,))
    buf = xyz_to_buffer(points, organized_shape=(3, 4))
    assert (buf.height, buf.width, buf.row_step) == (3, 4, 64)
    np.testing.assert_array_equal(buffer_to_xyz(buf), points.reshape(3, 4, 3))


def test_round_trip_extra_fields() -> None:
    rng = np.random.default_rng(4)
    points = _random_points(rng, (4, 5))
    label = rng.integers(0, 2**32, size=(4, 5), dtype=np.uint32)
    rgb = rng.integers(0, 2**24, size=(4, 5), dtype=np.uint32).view(np.float32)
    buf = xyz_to_buffer(points, extra_fields={"label": label, "rgb": rgb})
    assert buf.fields[3:] == (FieldSpec("label", 16, UINT32), FieldSpec("rgb", 20, FLOAT32))
    assert buf.point_step == 32
    fields = buffer_fields(buf)
    assert list(fields) == ["x", "y", "z", "label", "rgb"]
    assert fields["label"].dtype == np.uint32
    assert fields["rgb"].dtype == np.float32
    np.testing.assert_array_equal(fields["label"], label)
    np.testing.assert_array_equal(fields["rgb"].view(np.uint32), rgb.view(np.uint32))
    np.testing.assert_array_equal(fields["z"], points[..., 2])
    structured = buffer_to_structured(buf)
    assert structured.shape == (4, 5)
    assert structured.dtype.itemsize == 32
    np.testing.assert_array_equal(structured["label"], label)


def test_extra_fields_natural_alignment() -> None:
    rng = np.random.default_rng(5)
    points = _random_points(rng, (3,))
    extras = {
        "flag": np.array([1, 0, 1], dtype=np.uint8),
        "ring": np.array([7, 8, 9], dtype=np.uint16),
        "time": np.array([0.5, 1.5, 2.5], dtype=np.float64),
    }
    buf = xyz_to_buffer(points, extra_fields=extras)
    assert buf.fields[3:] == (
        FieldSpec("flag", 16, UINT8),
        FieldSpec("ring", 18, UINT16),
        FieldSpec("time", 24, FLOAT64),
    )
    assert buf.point_step == 32
    fields = buffer_fields(buf)
    for name, values in extras.items():
        np.testing.assert_array_equal(fields[name][0], values)


def test_round_trip_count_greater_than_one() -> None:
    rng = np.random.default_rng(6)
    points = _random_points(rng, (8,))
    normals = rng.normal(size=(8, 3)).astype(np.float32)
    buf = xyz_to_buffer(points, extra_fields={"normal": normals})
    assert buf.fields[3] == FieldSpec("normal", 16, FLOAT32, count=3)
    assert buf.point_step == 32
    structured = buffer_to_structured(buf)
    assert structured["normal"].shape == (1, 8, 3)
    np.testing.assert_array_equal(structured["normal"][0], normals)
    np.testing.assert_array_equal(buffer_fields(buf)["normal"][0], normals)


def test_decode_count_greater_than_one_built_by_hand() -> None:
    # x y z, then a 2-element int16 field at 12, point_step 16.
    values = [(1.0, 2.0, 3.0, -5, 6), (4.0, 5.0, 6.0, 300, -300)]
    data = b"".join(struct.pack("<fffhh", *v) for v in values)
    buf = CloudBuffer(
        height=1,
        width=2,
        fields=(*XYZ_FIELDS, FieldSpec("pair", 12, INT16, count=2)),
        is_bigendian=False,
        point_step=16,
        row_step=32,
        data=data,
        is_dense=True,
    )
    fields = buffer_fields(buf)
    assert fields["pair"].shape == (1, 2, 2)
    np.testing.assert_array_equal(fields["pair"][0], [[-5, 6], [300, -300]])
    np.testing.assert_array_equal(buffer_to_xyz(buf)[0], [v[:3] for v in values])


def test_decode_float64_xyz_built_by_hand() -> None:
    values = [(0.1, -0.2, 1.3), (2.5, 3.5, -4.5), (1e-9, 7.0, 8.0)]
    data = b"".join(struct.pack("<ddd8x", *v) for v in values)
    buf = CloudBuffer(
        height=1,
        width=3,
        fields=(
            FieldSpec("x", 0, FLOAT64),
            FieldSpec("y", 8, FLOAT64),
            FieldSpec("z", 16, FLOAT64),
        ),
        is_bigendian=False,
        point_step=32,
        row_step=96,
        data=data,
        is_dense=True,
    )
    xyz = buffer_to_xyz(buf)
    assert xyz.dtype == np.float32
    np.testing.assert_array_equal(xyz[0], np.array(values, dtype=np.float32))


def test_decode_big_endian_built_by_hand() -> None:
    values = [(1.5, -2.25, 3.0, 0xDEADBEEF), (-0.5, 0.125, 9.75, 42)]
    data = b"".join(struct.pack(">fffI", *v) for v in values)
    buf = CloudBuffer(
        height=1,
        width=2,
        fields=(*XYZ_FIELDS, FieldSpec("label", 12, UINT32)),
        is_bigendian=True,
        point_step=16,
        row_step=32,
        data=data,
        is_dense=True,
    )
    np.testing.assert_array_equal(buffer_to_xyz(buf)[0], [v[:3] for v in values])
    fields = buffer_fields(buf)
    assert fields["label"].dtype == np.uint32
    assert fields["label"].dtype.isnative
    np.testing.assert_array_equal(fields["label"][0], [0xDEADBEEF, 42])
    structured = buffer_to_structured(buf)
    assert structured.dtype["x"].byteorder == ">"
    np.testing.assert_array_equal(structured["label"][0], [0xDEADBEEF, 42])


def test_decode_row_step_padding() -> None:
    height, width, pad = 3, 4, 8
    rng = np.random.default_rng(7)
    points = _random_points(rng, (height, width))
    rows = [
        b"".join(struct.pack("<fff4x", *p) for p in row.tolist()) + b"\xab" * pad for row in points
    ]
    buf = _xyz_cloud(b"".join(rows), height, width, point_step=16, row_step=width * 16 + pad)
    np.testing.assert_array_equal(buffer_to_xyz(buf), points)
    assert buffer_to_structured(buf).shape == (height, width)


def test_decode_skips_unknown_bytes_and_accepts_bytes_like_data() -> None:
    # 'intensity' bytes at 12..15 and 16..23 are not declared: they must be ignored.
    values = [(1.0, 2.0, 3.0), (4.0, 5.0, 6.0)]
    data = b"".join(struct.pack("<fff12s", *v, b"\xff" * 12) for v in values)
    buf = _xyz_cloud(array.array("B", data), 1, 2, point_step=24)
    assert isinstance(buf.data, bytes)
    assert buffer_to_structured(buf).dtype.names == ("x", "y", "z")
    np.testing.assert_array_equal(buffer_to_xyz(buf)[0], values)


# ---------------------------------------------------------------- struct-built references


def test_decode_matches_struct_reference() -> None:
    values = [(0.0, 0.0, 1.0), (-1.25, 0.5, 2.0), (3.0, -4.0, 0.75)]
    data = b"".join(struct.pack("<fff4x", *v) for v in values)
    xyz = buffer_to_xyz(_xyz_cloud(data, 1, 3, point_step=16))
    np.testing.assert_array_equal(xyz[0], values)


def test_encode_xyz_is_byte_identical_to_struct() -> None:
    rng = np.random.default_rng(8)
    points = _random_points(rng, (25,))
    expected = b"".join(struct.pack("<fff4x", *p) for p in points.tolist())
    assert xyz_to_buffer(points).data == expected


def test_encode_xyzrgb_is_byte_identical_to_struct() -> None:
    # Azure Kinect driver xyzrgb layout: x@0 y@4 z@8 rgb@16 FLOAT32, point_step 32.
    rng = np.random.default_rng(9)
    points = _random_points(rng, (25,))
    rgb = rng.integers(0, 2**24, size=25, dtype=np.uint32).view(np.float32)
    buf = xyz_to_buffer(points, extra_fields={"rgb": rgb})
    assert buf.fields == (*XYZ_FIELDS, FieldSpec("rgb", 16, FLOAT32))
    assert buf.point_step == 32
    expected = b"".join(
        struct.pack("<fff4xI12x", *p, c)
        for p, c in zip(points.tolist(), rgb.view(np.uint32).tolist(), strict=True)
    )
    assert buf.data == expected


def test_encode_xyz_label_layout_matches_struct() -> None:
    rng = np.random.default_rng(10)
    points = _random_points(rng, (5,))
    label = np.arange(5, dtype=np.uint32) * 1000
    buf = xyz_to_buffer(points, extra_fields={"label": label})
    assert buf.fields[3] == FieldSpec("label", 16, UINT32)
    assert buf.point_step == 32
    expected = b"".join(
        struct.pack("<fff4xI12x", *p, c)
        for p, c in zip(points.tolist(), label.tolist(), strict=True)
    )
    assert buf.data == expected


def test_azure_kinect_organized_layout() -> None:
    rng = np.random.default_rng(11)
    points = _random_points(rng, (KINECT_HEIGHT, KINECT_WIDTH))
    points[rng.random((KINECT_HEIGHT, KINECT_WIDTH)) < 0.1] = np.nan
    flat = points.reshape(-1).tolist()
    data = struct.pack("<" + "fff4x" * (KINECT_HEIGHT * KINECT_WIDTH), *flat)
    buf = CloudBuffer(
        height=KINECT_HEIGHT,
        width=KINECT_WIDTH,
        fields=XYZ_FIELDS,
        is_bigendian=False,
        point_step=16,
        row_step=KINECT_WIDTH * 16,
        data=data,
        is_dense=False,
    )
    xyz = buffer_to_xyz(buf)
    assert xyz.shape == (KINECT_HEIGHT, KINECT_WIDTH, 3)
    np.testing.assert_array_equal(xyz, points)
    encoded = xyz_to_buffer(points)
    assert encoded == buf
    assert encoded.point_step == 16
    assert encoded.fields == XYZ_FIELDS


# ------------------------------------------------------------------------------ skip_nans


def test_skip_nans_drops_exactly_non_finite_rows() -> None:
    rng = np.random.default_rng(12)
    points = _random_points(rng, (5, 7))
    bad = rng.random((5, 7)) < 0.4
    axis = rng.integers(0, 3, size=(5, 7))
    rows, cols = np.nonzero(bad)
    for r, c in zip(rows, cols, strict=True):
        points[r, c, axis[r, c]] = [np.nan, np.inf, -np.inf][(r + c) % 3]
    xyz = buffer_to_xyz(xyz_to_buffer(points), skip_nans=True)
    np.testing.assert_array_equal(xyz, points[~bad])
    assert xyz.shape == (int((~bad).sum()), 3)
    assert np.isfinite(xyz).all()


# ----------------------------------------------------------------------------- validation


def test_row_step_too_small_raises() -> None:
    with pytest.raises(ValueError, match="row_step 30"):
        _xyz_cloud(b"\0" * 30, 1, 2, point_step=16, row_step=30)


def test_data_length_mismatch_raises() -> None:
    with pytest.raises(ValueError, match="len\\(data\\) = 31"):
        _xyz_cloud(b"\0" * 31, 1, 2, point_step=16)


def test_unknown_datatype_raises() -> None:
    with pytest.raises(ValueError, match="unknown datatype 9"):
        CloudBuffer(1, 1, (FieldSpec("x", 0, 9),), False, 4, 4, b"\0" * 4, True)


def test_field_beyond_point_step_raises() -> None:
    fields = (*XYZ_FIELDS[:2], FieldSpec("z", 10, FLOAT32))
    with pytest.raises(ValueError, match="ends at byte 14, beyond point_step 12"):
        CloudBuffer(1, 1, fields, False, 12, 12, b"\0" * 12, True)


def test_count_field_beyond_point_step_raises() -> None:
    fields = (*XYZ_FIELDS, FieldSpec("n", 12, INT8, count=5))
    with pytest.raises(ValueError, match="ends at byte 17"):
        CloudBuffer(1, 1, fields, False, 16, 16, b"\0" * 16, True)


def test_duplicate_field_and_bad_count_raise() -> None:
    with pytest.raises(ValueError, match="duplicate field name 'x'"):
        CloudBuffer(
            1, 1, (*XYZ_FIELDS, FieldSpec("x", 12, FLOAT32)), False, 16, 16, b"\0" * 16, True
        )
    with pytest.raises(ValueError, match="count 0"):
        CloudBuffer(1, 1, (FieldSpec("x", 0, FLOAT32, 0),), False, 4, 4, b"\0" * 4, True)


def test_missing_z_raises() -> None:
    buf = CloudBuffer(1, 1, XYZ_FIELDS[:2], False, 16, 16, b"\0" * 16, True)
    with pytest.raises(ValueError, match="'z'"):
        buffer_to_xyz(buf)


def test_integer_xyz_raises() -> None:
    fields = (FieldSpec("x", 0, INT16), FieldSpec("y", 2, INT16), FieldSpec("z", 4, INT16))
    buf = CloudBuffer(1, 1, fields, False, 6, 6, b"\0" * 6, True)
    with pytest.raises(ValueError, match="datatype 3"):
        buffer_to_xyz(buf)


@pytest.mark.parametrize("shape", [(5,), (5, 2), (2, 3, 4), (1, 2, 3, 3)])
def test_bad_points_shape_raises(shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError, match="points must have shape"):
        xyz_to_buffer(np.zeros(shape))


def test_bad_organized_shape_raises() -> None:
    with pytest.raises(ValueError, match="does not hold 6 points"):
        xyz_to_buffer(np.zeros((6, 3)), organized_shape=(4, 2))


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"z": np.zeros(4, np.float32)}, "collides"),
        ({"label": np.zeros(4, np.int64)}, "no PointField datatype"),
        ({"flag": np.zeros(4, bool)}, "no PointField datatype"),
        ({"label": np.zeros(3, np.uint32)}, "has shape \\(3,\\)"),
        ({"label": np.zeros((4, 2, 2), np.uint32)}, "has shape"),
        ({"": np.zeros(4, np.uint32)}, "non-empty"),
    ],
)
def test_bad_extra_field_raises(extra: dict[str, np.ndarray], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        xyz_to_buffer(np.zeros((4, 3)), extra_fields=extra)
