"""Pure-numpy codec for the ``sensor_msgs/msg/PointCloud2`` wire layout.

This module never imports ROS: :class:`CloudBuffer` holds exactly the fields a
``PointCloud2`` carries besides its header, and a thin adapter in the ROS package copies
them to and from the real message. All coordinates are in **metres**, expressed in the
cloud's ``header.frame_id`` (for the Azure Kinect depth camera ``depth_camera_link``:
optical axes, x right, y down, z forward).

Layout written by :func:`xyz_to_buffer` (always little-endian, ``is_bigendian=False``):

* ``x@0 y@4 z@8`` FLOAT32, then 4 padding bytes, so xyz occupies bytes 0..15 -- the layout
  of the Azure Kinect ROS driver (``PointCloud2Modifier::setPointCloud2FieldsByString("xyz")``,
  PCL ``PointXYZ``).
* Extra fields follow from offset 16 in the order of the ``extra_fields`` dict, each at the
  next offset that is a multiple of its element size (natural alignment; a ``count > 1``
  field is aligned to its element size too).
* ``point_step`` is then rounded up to a multiple of 16 (:data:`POINT_STEP_ALIGNMENT`).
  This single rule reproduces the driver's xyzrgb layout (``rgb@16``, ``point_step`` 32)
  and PCL's ``PointXYZL`` / ``PointXYZRGBL`` layouts (``label@16`` resp. ``rgb@16 label@20``,
  ``point_step`` 32). Padding bytes are zero.
* ``row_step == width * point_step`` (no row padding).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

__all__ = [
    "DATATYPE_DTYPES",
    "FLOAT32",
    "FLOAT64",
    "INT8",
    "INT16",
    "INT32",
    "POINT_STEP_ALIGNMENT",
    "UINT8",
    "UINT16",
    "UINT32",
    "XYZ_POINT_STEP",
    "CloudBuffer",
    "FieldSpec",
    "buffer_fields",
    "buffer_to_structured",
    "buffer_to_xyz",
    "xyz_to_buffer",
]

# sensor_msgs/msg/PointField datatype constants (same values as the message definition).
INT8 = 1
UINT8 = 2
INT16 = 3
UINT16 = 4
INT32 = 5
UINT32 = 6
FLOAT32 = 7
FLOAT64 = 8

#: PointField datatype -> numpy element dtype (native byte order; the codec applies
#: ``is_bigendian`` itself).
DATATYPE_DTYPES: MappingProxyType[int, np.dtype] = MappingProxyType(
    {
        INT8: np.dtype(np.int8),
        UINT8: np.dtype(np.uint8),
        INT16: np.dtype(np.int16),
        UINT16: np.dtype(np.uint16),
        INT32: np.dtype(np.int32),
        UINT32: np.dtype(np.uint32),
        FLOAT32: np.dtype(np.float32),
        FLOAT64: np.dtype(np.float64),
    }
)

_DTYPE_DATATYPES: MappingProxyType[np.dtype, int] = MappingProxyType(
    {dtype: datatype for datatype, dtype in DATATYPE_DTYPES.items()}
)

#: ``point_step`` of an xyz cloud written by :func:`xyz_to_buffer` (x, y, z FLOAT32 + 4 pad).
XYZ_POINT_STEP = 16
#: :func:`xyz_to_buffer` rounds ``point_step`` up to a multiple of this many bytes.
POINT_STEP_ALIGNMENT = 16

_XYZ = ("x", "y", "z")


@dataclass(frozen=True)
class FieldSpec:
    """One ``sensor_msgs/msg/PointField``: a named field of every point.

    ``offset`` is in bytes from the start of the point, ``datatype`` one of the PointField
    constants (:data:`FLOAT32`, ...), ``count`` the number of consecutive elements.
    """

    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass(frozen=True)
class CloudBuffer:
    """Everything a ``sensor_msgs/msg/PointCloud2`` carries besides ``header``.

    ``height == 1`` for an unorganized cloud, ``height x width`` pixels for an organized one.
    Point ``(r, c)`` starts at byte ``r * row_step + c * point_step`` of ``data``; bytes not
    covered by a field (padding, unknown content, row padding) are ignored when decoding.

    ``data`` may be given as any bytes-like object (``bytearray``, ``memoryview``,
    ``array.array('B')`` as rclpy returns it); it is stored as ``bytes``. ``fields`` may be
    any iterable of :class:`FieldSpec`; it is stored as a tuple.

    Raises:
        ValueError: negative sizes, ``row_step < width * point_step``,
            ``len(data) != height * row_step``, an unknown datatype, ``count < 1``, a
            negative offset, a field extending past ``point_step`` or a duplicate/empty
            field name. The message names the offending value.
    """

    height: int
    width: int
    fields: tuple[FieldSpec, ...]
    is_bigendian: bool
    point_step: int
    row_step: int
    data: bytes
    is_dense: bool

    def __post_init__(self) -> None:
        object.__setattr__(self, "fields", tuple(self.fields))
        # Any bytes-like ``data`` becomes bytes; for a bytes object ``bytes(data)`` is the object.
        object.__setattr__(self, "data", bytes(self.data))
        object.__setattr__(self, "is_bigendian", bool(self.is_bigendian))
        object.__setattr__(self, "is_dense", bool(self.is_dense))
        for attr in ("height", "width", "point_step", "row_step"):
            value = getattr(self, attr)
            if value < 0:
                raise ValueError(f"{attr} must be >= 0, got {value}")
        if self.row_step < self.width * self.point_step:
            raise ValueError(
                f"row_step {self.row_step} < width * point_step "
                f"= {self.width} * {self.point_step} = {self.width * self.point_step}"
            )
        expected = self.height * self.row_step
        if len(self.data) != expected:
            raise ValueError(
                f"len(data) = {len(self.data)} != height * row_step "
                f"= {self.height} * {self.row_step} = {expected}"
            )
        seen: set[str] = set()
        for field in self.fields:
            _check_field(field, self.point_step)
            if field.name in seen:
                raise ValueError(f"duplicate field name {field.name!r}")
            seen.add(field.name)


def _check_field(field: FieldSpec, point_step: int) -> None:
    if not field.name:
        raise ValueError(f"field name must be a non-empty string, got {field.name!r}")
    if field.datatype not in DATATYPE_DTYPES:
        raise ValueError(f"field {field.name!r} has unknown datatype {field.datatype}")
    if field.count < 1:
        raise ValueError(f"field {field.name!r} has count {field.count}, must be >= 1")
    if field.offset < 0:
        raise ValueError(f"field {field.name!r} has negative offset {field.offset}")
    end = field.offset + DATATYPE_DTYPES[field.datatype].itemsize * field.count
    if end > point_step:
        raise ValueError(f"field {field.name!r} ends at byte {end}, beyond point_step {point_step}")


def _element_dtype(datatype: int, is_bigendian: bool) -> np.dtype:
    return DATATYPE_DTYPES[datatype].newbyteorder(">" if is_bigendian else "<")


def _point_dtype(fields: tuple[FieldSpec, ...], point_step: int, is_bigendian: bool) -> np.dtype:
    """Structured dtype with explicit offsets and ``itemsize == point_step``."""
    formats = []
    for field in fields:
        element = _element_dtype(field.datatype, is_bigendian)
        formats.append(element if field.count == 1 else (element, (field.count,)))
    return np.dtype(
        {
            "names": [field.name for field in fields],
            "formats": formats,
            "offsets": [field.offset for field in fields],
            "itemsize": point_step,
        }
    )


def _strided_view(buf: CloudBuffer, fields: tuple[FieldSpec, ...]) -> np.ndarray:
    """Read-only (height, width) view of ``fields`` over ``buf.data`` (no copy)."""
    dtype = _point_dtype(fields, buf.point_step, buf.is_bigendian)
    if buf.height == 0 or buf.width == 0:
        return np.empty((buf.height, buf.width), dtype=dtype)
    return np.ndarray(
        shape=(buf.height, buf.width),
        dtype=dtype,
        buffer=buf.data,
        strides=(buf.row_step, buf.point_step),
    )


def buffer_to_structured(buf: CloudBuffer) -> np.ndarray:
    """Decode ``buf`` into a structured array of shape ``(height, width)``.

    The dtype has one field per :class:`FieldSpec` at its explicit offset, element type
    from :data:`DATATYPE_DTYPES` in the buffer's byte order (``>`` when ``is_bigendian``,
    otherwise ``<``) and ``itemsize == point_step``, so padding and unknown bytes are
    carried but never interpreted; row padding beyond ``width * point_step`` is dropped.
    A field with ``count > 1`` is a subarray field (``arr[name].shape == (H, W, count)``).
    Coordinates are metres in the cloud's ``header.frame_id``.

    Returns:
        A new, writable, C-contiguous array (a copy; it does not reference ``buf.data``).
    """
    return _strided_view(buf, buf.fields).copy()


def buffer_to_xyz(buf: CloudBuffer, *, skip_nans: bool = False) -> np.ndarray:
    """Decode the ``x``, ``y``, ``z`` fields of ``buf`` as float32 metres.

    Coordinates are in the cloud's ``header.frame_id`` (e.g. ``depth_camera_link``,
    optical axes x right, y down, z forward). FLOAT32 and FLOAT64 coordinates are accepted
    (FLOAT64 is cast to float32); other fields are ignored.

    Args:
        buf: the cloud.
        skip_nans: if False, return the organized ``(height, width, 3)`` array with invalid
            points (NaN) kept; if True, return ``(M, 3)`` in row-major order with every
            point whose x, y or z is non-finite (NaN or +-inf) dropped.

    Returns:
        float32 array, ``(height, width, 3)`` or ``(M, 3)``.

    Raises:
        ValueError: ``x``, ``y`` or ``z`` is missing, has ``count != 1`` or is not a
            FLOAT32/FLOAT64 field.
    """
    by_name = {field.name: field for field in buf.fields}
    missing = [name for name in _XYZ if name not in by_name]
    if missing:
        raise ValueError(f"point cloud lacks field(s) {missing}; has {sorted(by_name)}")
    xyz_fields = tuple(by_name[name] for name in _XYZ)
    for field in xyz_fields:
        if field.datatype not in (FLOAT32, FLOAT64):
            raise ValueError(
                f"field {field.name!r} has datatype {field.datatype}; "
                f"expected FLOAT32 ({FLOAT32}) or FLOAT64 ({FLOAT64})"
            )
        if field.count != 1:
            raise ValueError(f"field {field.name!r} has count {field.count}, expected 1")
    view = _strided_view(buf, xyz_fields)
    xyz = np.empty((buf.height, buf.width, 3), dtype=np.float32)
    for axis, name in enumerate(_XYZ):
        xyz[..., axis] = view[name]
    if skip_nans:
        flat = xyz.reshape(-1, 3)
        return flat[np.isfinite(flat).all(axis=1)]
    return xyz


def buffer_fields(buf: CloudBuffer) -> dict[str, np.ndarray]:
    """Return every field of ``buf`` as a plain native-byte-order array.

    Keys are field names in ``buf.fields`` order; a field with ``count == 1`` has shape
    ``(height, width)``, one with ``count > 1`` shape ``(height, width, count)``; the dtype
    is the field's :data:`DATATYPE_DTYPES` entry. Coordinates are metres in the cloud's
    ``header.frame_id``. Each array is a new C-contiguous copy.
    """
    view = _strided_view(buf, buf.fields)
    return {
        field.name: np.ascontiguousarray(view[field.name], dtype=DATATYPE_DTYPES[field.datatype])
        for field in buf.fields
    }


def _round_up(value: int, multiple: int) -> int:
    return -(-value // multiple) * multiple


def xyz_to_buffer(
    points: np.ndarray,
    *,
    extra_fields: dict[str, np.ndarray] | None = None,
    organized_shape: tuple[int, int] | None = None,
) -> CloudBuffer:
    """Encode points (metres, in the cloud's ``header.frame_id``) as a :class:`CloudBuffer`.

    Layout: see the module docstring -- ``x@0 y@4 z@8`` FLOAT32, extras from offset 16 in
    dict order at natural alignment, ``point_step`` rounded up to a multiple of 16,
    little-endian, ``row_step = width * point_step``. ``{'rgb': float32}`` gives the Azure
    Kinect driver's xyzrgb layout (``rgb@16``, ``point_step`` 32).

    Args:
        points: ``(N, 3)`` (unorganized: ``height = 1``, ``width = N``) or ``(H, W, 3)``
            (organized: ``height = H``, ``width = W``); cast to float32. Invalid pixels of
            an organized cloud should be NaN.
        extra_fields: name -> array whose leading shape equals ``points.shape[:-1]``
            (``(N,)`` / ``(H, W)``: ``count = 1``) optionally followed by one more axis of
            length ``k`` (``count = k``). The dtype must be one of
            :data:`DATATYPE_DTYPES` (int8 ... float64; not int64/bool -- cast first); it
            sets the PointField datatype. ROS ``rgb`` is conventionally FLOAT32 holding
            ``0x00RRGGBB`` bits (``uint32_array.view(np.float32)``).
        organized_shape: optional ``(H, W)`` with ``H * W`` equal to the number of points;
            overrides the height/width derived from ``points.shape`` (row-major order).

    Returns:
        The buffer; ``is_dense`` is True iff every x, y, z is finite.

    Raises:
        ValueError: bad ``points`` shape, ``organized_shape`` not matching the number of
            points, an extra field named x/y/z or empty, of unsupported dtype or of
            mismatching shape.
    """
    xyz = np.asarray(points, dtype=np.float32)
    if xyz.ndim not in (2, 3) or xyz.shape[-1] != 3:
        raise ValueError(f"points must have shape (N, 3) or (H, W, 3), got {xyz.shape}")
    lead_shape = xyz.shape[:-1]
    n_points = int(np.prod(lead_shape))
    if organized_shape is not None:
        height, width = (int(v) for v in organized_shape)
        if height < 0 or width < 0 or height * width != n_points:
            raise ValueError(
                f"organized_shape {tuple(organized_shape)} does not hold {n_points} points"
            )
    elif xyz.ndim == 3:
        height, width = lead_shape
    else:
        height, width = 1, n_points

    fields = [FieldSpec(name, 4 * axis, FLOAT32) for axis, name in enumerate(_XYZ)]
    columns: list[tuple[str, np.ndarray]] = []
    offset = XYZ_POINT_STEP
    for name, values in (extra_fields or {}).items():
        field, column = _extra_field(name, values, lead_shape, offset)
        fields.append(field)
        columns.append((name, column))
        offset = field.offset + column.dtype.itemsize * field.count
    point_step = _round_up(offset, POINT_STEP_ALIGNMENT)

    out = np.zeros(n_points, dtype=_point_dtype(tuple(fields), point_step, is_bigendian=False))
    flat_xyz = xyz.reshape(n_points, 3)
    for axis, name in enumerate(_XYZ):
        out[name] = flat_xyz[:, axis]
    for name, column in columns:
        out[name] = column.reshape((n_points, *column.shape[len(lead_shape) :]))
    return CloudBuffer(
        height=height,
        width=width,
        fields=tuple(fields),
        is_bigendian=False,
        point_step=point_step,
        row_step=width * point_step,
        data=out.tobytes(),
        is_dense=bool(np.isfinite(flat_xyz).all()),
    )


def _extra_field(
    name: str, values: np.ndarray, lead_shape: tuple[int, ...], min_offset: int
) -> tuple[FieldSpec, np.ndarray]:
    """FieldSpec (at the next naturally aligned offset) and the validated column array."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"extra field name must be a non-empty string, got {name!r}")
    if name in _XYZ:
        raise ValueError(f"extra field {name!r} collides with the xyz fields")
    column = np.asarray(values)
    element = column.dtype.newbyteorder("=")
    if element not in _DTYPE_DATATYPES:
        raise ValueError(
            f"extra field {name!r} has dtype {column.dtype}, which has no PointField "
            "datatype; use int8/uint8/int16/uint16/int32/uint32/float32/float64"
        )
    if column.shape[: len(lead_shape)] != lead_shape or column.ndim > len(lead_shape) + 1:
        raise ValueError(
            f"extra field {name!r} has shape {column.shape}; expected {lead_shape} "
            f"or {(*lead_shape, 'k')}"
        )
    count = column.shape[-1] if column.ndim > len(lead_shape) else 1
    if count < 1:
        raise ValueError(f"extra field {name!r} has count {count}, must be >= 1")
    offset = _round_up(min_offset, element.itemsize)
    return FieldSpec(name, offset, _DTYPE_DATATYPES[element], count), column
