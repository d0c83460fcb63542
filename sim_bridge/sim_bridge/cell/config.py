"""Parameters of the simulated cell and of its wrist depth camera.

Frames and units: SI (m, rad, s, kg). Every position is in the robot base frame
(``panda_link0``, z up), which is also the simulation's world frame (docs/ARCHITECTURE.md,
"Conventions"): the cell requires the robot base at the world origin. The layout defaults are
the authors' simulated cell; the camera defaults are an Azure Kinect in NFOV_2X2BINNED mode
(docs/ARCHITECTURE.md, Hardware contract) mounted on the Panda hand.

Both dataclasses are frozen (hashable, safe to share between worlds) and validated on
construction: a bad value raises :class:`ValueError` naming the field and the value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim_bridge.cell.camera import intrinsics_matrix
from sim_bridge.cell.robot_config import RobotConfig
from sqpd_core.cell import DEFAULT_CAPTURE_JOINTS, DEFAULT_HAND_TO_CAMERA, CellGeometry

__all__ = ["DEFAULT_CAPTURE_JOINTS", "DEFAULT_HAND_TO_CAMERA", "CameraConfig", "CellConfig"]

FloatArray = NDArray[np.float64]


def _require(condition: bool, name: str, value: object, what: str) -> None:
    """Raise ``ValueError`` naming the field unless ``condition`` holds."""
    if not condition:
        raise ValueError(f"{name} must be {what}, got {value!r}")


def _finite(value: float) -> bool:
    return isinstance(value, int | float) and math.isfinite(value)


def _positive(value: float, name: str) -> None:
    _require(_finite(value) and value > 0.0, name, value, "finite and > 0")


def _non_negative(value: float, name: str) -> None:
    _require(_finite(value) and value >= 0.0, name, value, "finite and >= 0")


def _vector(values: Sequence[float], length: int, name: str, positive: bool = False) -> None:
    ok = len(values) == length and all(_finite(v) for v in values)
    if positive:
        ok = ok and all(v > 0.0 for v in values)
    _require(ok, name, values, f"{length} finite{' positive' if positive else ''} numbers")


@dataclass(frozen=True)
class CellConfig:
    """The simulated cell: tables, workspace, physics, scene generation and capture pose."""

    #: Table height, workspace box and push length: the one owner, shared with sqpd_core.
    geometry: CellGeometry = field(default_factory=CellGeometry)
    #: Workspace ("high") table box, full size x, y, z [m].
    table_size: tuple[float, float, float] = (0.5, 0.895, 0.05)
    #: Centre of the workspace table in x, y [m]; its z follows from ``geometry.table_z``.
    table_xy: tuple[float, float] = (0.405, -0.0375)
    #: Robot mount ("low") table box, full size x, y, z [m].
    mount_table_size: tuple[float, float, float] = (0.8, 0.6, 0.075)
    #: Centre of the robot mount table [m] (top 12 mm below the robot base, as the authors').
    mount_table_center: tuple[float, float, float] = (0.26, 0.0, -0.0495)
    #: Height of the ground plane [m].
    ground_z: float = -0.8
    #: Physics time step [s] (PyBullet's 240 Hz default).
    time_step: float = 1.0 / 240.0
    #: Gravity along the base z axis [m/s^2].
    gravity: float = -9.8
    #: Constraint solver iterations per step (PyBullet default 50; more = stiffer contacts).
    solver_iterations: int = 100
    #: Object friction: lateral (Coulomb coefficient) and spinning [m] (authors' values).
    object_lateral_friction: float = 0.4
    object_spinning_friction: float = 0.002
    #: Lateral friction of the workspace table top (authors' value).
    table_lateral_friction: float = 1.0
    #: Factor on every object's library mass (``ObjectSpec.mass``) [-]; 1 = the library's.
    object_mass_scale: float = 1.0
    #: Centre of mass of every object in its body frame, as a fraction of the half extents
    #: along body x, y, z [-], each in [-0.5, 0.5] (so it stays well inside the object);
    #: (0, 0, 0) = the geometric centre (uniform density).
    object_com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: random_drop: side of the square the object centres are drawn in [m].
    placement_square: float = 0.2
    #: random_drop: minimum distance between two object centres in the xy plane [m].
    min_object_distance: float = 0.07
    #: random_drop: gap between an object's lowest point and the table top at release [m].
    drop_clearance: float = 0.01
    #: random_drop: the settle test runs every ``settle_interval`` seconds of sim time [s].
    settle_interval: float = 0.1
    #: random_drop: give up settling after this much sim time [s].
    settle_timeout: float = 4.0
    #: random_drop: settled when the summed squared displacement of all object centres over
    #: one interval is below this [m^2] (the authors' 1e-6) ...
    settle_displacement: float = 1e-6
    #: ... and no object turned by more than this over the interval [rad].
    settle_rotation: float = 1e-3
    #: random_drop: an object rests on the table when its lowest point is within this of the
    #: table top [m] ...
    max_bottom_gap: float = 0.005
    #: ... and one of its faces is flat on it: the face normal within this of vertical [rad].
    max_tilt: float = math.radians(5.0)
    #: random_drop: minimum visible fraction of each object's unoccluded pixel area.
    min_visible_fraction: float = 0.4
    #: Arm joints [rad] the wrist camera captures the scene from (see DEFAULT_CAPTURE_JOINTS).
    capture_joints: tuple[float, ...] = DEFAULT_CAPTURE_JOINTS
    #: The simulated Panda (its base must stay at the world origin).
    robot: RobotConfig = field(default_factory=RobotConfig)

    def __post_init__(self) -> None:
        _require(isinstance(self.geometry, CellGeometry), "geometry", self.geometry,
                 "a CellGeometry")
        _vector(self.table_size, 3, "table_size", positive=True)
        _vector(self.table_xy, 2, "table_xy")
        _vector(self.mount_table_size, 3, "mount_table_size", positive=True)
        _vector(self.mount_table_center, 3, "mount_table_center")
        _require(
            _finite(self.ground_z) and self.ground_z < self.geometry.table_z - self.table_size[2],
            "ground_z", self.ground_z, "finite and below the workspace table",
        )
        for name in ("time_step", "settle_interval", "settle_timeout",
                     "settle_displacement", "settle_rotation", "max_bottom_gap", "max_tilt",
                     "placement_square"):
            _positive(getattr(self, name), name)
        for name in ("object_lateral_friction", "object_spinning_friction",
                     "table_lateral_friction", "min_object_distance", "drop_clearance"):
            _non_negative(getattr(self, name), name)
        _positive(self.object_mass_scale, "object_mass_scale")
        _vector(self.object_com_offset, 3, "object_com_offset")
        _require(all(-0.5 <= v <= 0.5 for v in self.object_com_offset), "object_com_offset",
                 self.object_com_offset, "fractions of the half extents in [-0.5, 0.5]")
        object.__setattr__(self, "object_com_offset",
                           tuple(float(v) for v in self.object_com_offset))
        _require(_finite(self.gravity) and self.gravity < 0.0, "gravity", self.gravity,
                 "finite and < 0 (down along the base z axis)")
        _require(isinstance(self.solver_iterations, int) and self.solver_iterations > 0,
                 "solver_iterations", self.solver_iterations, "an integer > 0")
        _require(self.settle_timeout >= self.settle_interval, "settle_timeout",
                 self.settle_timeout, f">= settle_interval ({self.settle_interval})")
        _require(self.max_tilt < math.pi / 4, "max_tilt", self.max_tilt, "< pi/4 rad")
        _require(_finite(self.min_visible_fraction) and 0.0 <= self.min_visible_fraction <= 1.0,
                 "min_visible_fraction", self.min_visible_fraction, "in [0, 1]")
        _require(self.placement_square <= min(self.geometry.workspace_size), "placement_square",
                 self.placement_square, f"<= the workspace size {self.geometry.workspace_size}")
        _vector(self.capture_joints, 7, "capture_joints")
        _require(isinstance(self.robot, RobotConfig), "robot", self.robot, "a RobotConfig")
        _require(
            tuple(self.robot.base_position) == (0.0, 0.0, 0.0)
            and tuple(self.robot.base_orientation) == (0.0, 0.0, 0.0, 1.0),
            "robot.base_position/base_orientation",
            (self.robot.base_position, self.robot.base_orientation),
            "the identity (the cell's world frame is the robot base frame)",
        )

    @property
    def table_center(self) -> FloatArray:
        """(3,) float64, centre of the workspace table box in the base frame [m]."""
        return self.table_center_at(self.geometry.table_z)

    def table_center_at(self, table_z: float) -> FloatArray:
        """(3,) float64, centre of the workspace table box whose top is at ``table_z`` [m]."""
        return np.array([*self.table_xy, table_z - self.table_size[2] / 2.0])

    @property
    def workspace_bounds(self) -> FloatArray:
        """(3, 2) float64, [min, max] of the workspace box along x, y, z in the base frame [m]."""
        return np.array(self.geometry.workspace_bounds)


@dataclass(frozen=True)
class CameraConfig:
    """A pinhole depth camera with the Azure Kinect's NFOV_2X2BINNED image and range.

    The intrinsics are approximate (fx = fy ~ 252 px derived from the 1024^2-normalised raw
    calibration, principal point at the image centre, no distortion): copy K from a recorded
    real ``depth/camera_info`` when available. Pixel (u, v) = (column, row) with the centre of
    the top-left pixel at (0, 0), so u = fx x / z + cx in the optical frame.
    """

    #: Image size [px] (NFOV_2X2BINNED: 320 x 288).
    width: int = 320
    height: int = 288
    #: Focal lengths and principal point [px] (approximate, see the class docstring).
    fx: float = 252.0
    fy: float = 252.0
    cx: float = 159.5
    cy: float = 143.5
    #: Renderer clip planes [m]; they only bound what is rasterised, valid depth is below.
    near_clip: float = 0.01
    far_clip: float = 10.0
    #: Operating range [m]: pixels whose depth (optical z) is outside become NaN
    #: (NFOV 2x2 binned: 0.5-5.46 m).
    min_depth: float = 0.5
    max_depth: float = 5.46
    #: Point noise of appendix C.1 [m]: every point moves by m v, v uniform on the unit sphere,
    #: m ~ N(0, point_noise_std^2); the paper's value is 0.001 m. 0 disables it.
    point_noise_std: float = 0.001
    #: Depth noise on top of the point noise (off by default, as in the paper's simulation):
    #: Gaussian along the optical axis with sigma = depth_noise_base + depth_noise_scale * depth,
    #: a simplified time-of-flight model (the Kinect's spec: random error sigma <= 17 mm,
    #: systematic error < 11 mm + 0.1 % of distance).
    depth_noise: bool = False
    depth_noise_base: float = 0.0015  # [m]
    depth_noise_scale: float = 0.001  # [m per m of depth]
    #: Pose of ``depth_camera_link`` (optical) in the hand frame, 4 x 4 rows [m]; any (4, 4)
    #: array-like is accepted and stored as nested tuples. See DEFAULT_HAND_TO_CAMERA.
    hand_to_camera: tuple[tuple[float, ...], ...] = DEFAULT_HAND_TO_CAMERA

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            _require(isinstance(value, int) and value > 0, name, value, "an integer > 0")
        for name in ("fx", "fy", "near_clip", "min_depth", "depth_noise_base",
                     "depth_noise_scale"):
            _positive(getattr(self, name), name)
        _require(_finite(self.cx) and -0.5 <= self.cx <= self.width - 0.5, "cx", self.cx,
                 f"inside the image [-0.5, {self.width - 0.5}] px")
        _require(_finite(self.cy) and -0.5 <= self.cy <= self.height - 0.5, "cy", self.cy,
                 f"inside the image [-0.5, {self.height - 0.5}] px")
        _require(_finite(self.max_depth) and self.max_depth > self.min_depth, "max_depth",
                 self.max_depth, f"> min_depth ({self.min_depth})")
        _require(self.near_clip < self.min_depth, "near_clip", self.near_clip,
                 f"< min_depth ({self.min_depth})")
        _require(_finite(self.far_clip) and self.far_clip > self.max_depth, "far_clip",
                 self.far_clip, f"> max_depth ({self.max_depth})")
        _non_negative(self.point_noise_std, "point_noise_std")
        _require(isinstance(self.depth_noise, bool), "depth_noise", self.depth_noise, "a bool")
        object.__setattr__(self, "hand_to_camera", _rigid_rows(self.hand_to_camera,
                                                               "hand_to_camera"))

    @property
    def intrinsics(self) -> FloatArray:
        """(3, 3) float64 intrinsic matrix K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] [px]."""
        return intrinsics_matrix(self.fx, self.fy, self.cx, self.cy)

    @property
    def hand_to_camera_matrix(self) -> FloatArray:
        """(4, 4) float64, pose of ``depth_camera_link`` in the hand frame [m]."""
        return np.array(self.hand_to_camera, dtype=np.float64)


def _rigid_rows(value: ArrayLike, name: str) -> tuple[tuple[float, ...], ...]:
    """A (4, 4) rigid transform as nested tuples; ``ValueError`` if it is not one."""
    T = np.asarray(value, dtype=np.float64)
    _require(T.shape == (4, 4) and bool(np.all(np.isfinite(T))), name, value,
             "a finite (4, 4) transform")
    R = T[:3, :3]
    rigid = (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0.0
             and np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9))
    _require(bool(rigid), name, value, "a rigid transform (orthonormal R, det +1, last row "
             "[0, 0, 0, 1])")
    return tuple(tuple(float(v) for v in row) for row in T)
