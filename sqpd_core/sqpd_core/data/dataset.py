"""The on-disk push-tuple format: one compressed ``.npz`` per tuple, one directory per split.

A tuple is one push applied to one scene: the objects (shape and pose before/after), the push,
and the labelled 2048-point cloud seen by the camera before the push. Files are named
``{sequence:06d}_{step:02d}.npz`` and are written atomically (temp file + rename) with fixed zip
timestamps, so a resumed or repeated generation gives byte-identical files for the same seed.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from sqpd_core.data.objects import ShapeClass
from sqpd_core.provenance import atomic_output

_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)  # fixed member timestamps: reproducible bytes


@dataclass(frozen=True)
class PushTuple:
    """One push of one scene (N objects), everything in the robot base frame, SI units.

    Attributes:
        names: (N,) str, library names of the objects (e.g. ``box_known_3``).
        shape_class: (N,) uint8, :class:`ShapeClass` values.
        sizes: (N, 3) float64, superquadric half-extents a1 a2 a3 [m] along the body axes of
            ``poses_before`` / ``poses_after``.
        e1, e2: (N,) float64, superquadric exponents of the ground-truth primitives.
        poses_before, poses_after: (N, 4, 4) float64, object poses before / after the push.
        push_start: (3,) float64, start point of the gripper tip [m].
        push_yaw: () float64, push direction (cos, sin, 0) angle [rad].
        push_distance: () float64, push length [m].
        table_z: () float64, table top height [m].
        cloud: (M, 3) float32, camera points before the push after the preprocessing's crop and
            table cut [m] (a few noisy table points survive the cut; M = 2048, or 0
            if the generator stored no cloud).
        cloud_labels: (M,) uint8, 0 = not an object, i + 1 = object i.
        seed, sequence, step: () int64, the generator seed, sequence index and push index.
    """

    names: np.ndarray
    shape_class: np.ndarray
    sizes: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    poses_before: np.ndarray
    poses_after: np.ndarray
    push_start: np.ndarray
    push_yaw: np.ndarray
    push_distance: np.ndarray
    table_z: np.ndarray
    cloud: np.ndarray
    cloud_labels: np.ndarray
    seed: np.ndarray
    sequence: np.ndarray
    step: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.names)
        expected = {
            "shape_class": (n,), "sizes": (n, 3), "e1": (n,), "e2": (n,),
            "poses_before": (n, 4, 4), "poses_after": (n, 4, 4), "push_start": (3,),
            "push_yaw": (), "push_distance": (), "table_z": (), "seed": (), "sequence": (),
            "step": (),
        }
        for name, shape in expected.items():
            actual = np.shape(getattr(self, name))
            if actual != shape:
                raise ValueError(f"{name}: expected shape {shape}, got {actual}")
        m = len(self.cloud)
        if np.shape(self.cloud) != (m, 3) or np.shape(self.cloud_labels) != (m,):
            raise ValueError(f"cloud/cloud_labels: expected (M, 3)/(M,), got "
                             f"{np.shape(self.cloud)}/{np.shape(self.cloud_labels)}")
        if n and not set(np.unique(self.shape_class)) <= {int(c) for c in ShapeClass}:
            raise ValueError(f"shape_class: unknown values {np.unique(self.shape_class)}")

    @property
    def num_objects(self) -> int:
        return len(self.names)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Field name -> array, with the dtypes stored on disk."""
        dtypes = {"names": np.str_, "shape_class": np.uint8, "cloud": np.float32,
                  "cloud_labels": np.uint8, "seed": np.int64, "sequence": np.int64,
                  "step": np.int64}
        return {f.name: np.asarray(getattr(self, f.name), dtype=dtypes.get(f.name, np.float64))
                for f in fields(self)}


def tuple_filename(sequence: int, step: int) -> str:
    """The file name of push ``step`` of sequence ``sequence``."""
    return f"{sequence:06d}_{step:02d}.npz"


def save_tuple(directory: Path, item: PushTuple) -> Path:
    """Write ``item`` into ``directory`` atomically; returns the file path."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / tuple_filename(int(item.sequence), int(item.step))
    with (atomic_output(path) as tmp,
          zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive):
        for name, array in item.to_arrays().items():
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.asarray(array, order="C"), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, buffer.getvalue())
    return path


def load_tuple(path: Path) -> PushTuple:
    """Read one tuple written by :func:`save_tuple`."""
    with np.load(path, allow_pickle=False) as data:
        missing = {f.name for f in fields(PushTuple)} - set(data.files)
        if missing:
            raise ValueError(f"{path}: not a push tuple, missing {sorted(missing)}")
        return PushTuple(**{f.name: data[f.name] for f in fields(PushTuple)})


def tuple_paths(directory: Path) -> list[Path]:
    """Every tuple file of a split directory, in (sequence, step) order."""
    return sorted(Path(directory).glob("[0-9]*_[0-9]*.npz"))


def iter_split(directory: Path) -> Iterator[PushTuple]:
    """Load the tuples of a split directory one by one, in order."""
    for path in tuple_paths(directory):
        yield load_tuple(path)
