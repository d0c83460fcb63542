"""The cell's geometry: the one owner of the table height, the workspace box, the push length, the
nominal wrist-camera mount and the camera capture pose.

Every other place (the simulated cell, preprocessing, the push sampler, the dynamics service, the
benchmark, the node parameters' defaults) takes these values from :class:`CellGeometry`; nothing
else writes 0.243 or 0.192. On a real cell, measure the table height in the robot base frame and
pass it (the ``table_z`` node parameter); the defaults are the simulated cell's, which are the
authors' (appendix D.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class CellGeometry:
    """Where the objects live, in the robot base frame (``panda_link0``/``fr3_link0``, z up)."""

    #: Height of the table top above the robot base [m].
    table_z: float = 0.243
    #: Centre of the workspace footprint, x y [m].
    workspace_center: tuple[float, float] = (0.405, 0.0)
    #: Workspace footprint, full size x y [m]: x in [0.149, 0.661], y in [-0.256, 0.256].
    workspace_size: tuple[float, float] = (0.512, 0.512)
    #: Workspace height above the table top [m] (the voxel grid's 48 x 4 mm).
    workspace_height: float = 0.192
    #: Travel of one push of the push primitive [m] (appendix D.1); the learned models were
    #: trained on pushes of this length and predict nothing else.
    push_distance: float = 0.10

    def __post_init__(self) -> None:
        if not math.isfinite(self.table_z):
            raise ValueError(f"table_z must be finite [m], got {self.table_z}")
        if len(self.workspace_center) != 2 or not all(map(math.isfinite, self.workspace_center)):
            raise ValueError(f"workspace_center must be 2 finite numbers [m], got "
                             f"{self.workspace_center}")
        if len(self.workspace_size) != 2 or not all(v > 0 and math.isfinite(v)
                                                    for v in self.workspace_size):
            raise ValueError(f"workspace_size must be 2 finite numbers > 0 [m], got "
                             f"{self.workspace_size}")
        for name in ("workspace_height", "push_distance"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be finite and > 0 [m], got {value}")

    @property
    def workspace_bounds(self) -> tuple[tuple[float, float], tuple[float, float],
                                        tuple[float, float]]:
        """((x_min, x_max), (y_min, y_max), (z_min, z_max)) of the workspace box [m].

        z spans the table top to ``workspace_height`` above it.
        """
        (cx, cy), (sx, sy) = self.workspace_center, self.workspace_size
        return ((cx - sx / 2, cx + sx / 2), (cy - sy / 2, cy + sy / 2),
                (self.table_z, self.table_z + self.workspace_height))


#: Nominal pose of ``depth_camera_link`` (optical: x right, y down, z forward) in the
#: ``panda_hand`` frame (4 x 4, m). Bracket CAD value for a wrist-mounted Azure Kinect: the
#: depth camera's optical axis is parallel to the hand z axis (the approach direction), 7 cm off
#: it along hand +x (clear of the 6 cm thick hand body and outside the fingers' plane, hand y)
#: and 3 cm forward of the flange. The optical x/y axes are the hand's x/y. On the real robot
#: replace it by the hand-eye calibration result; the perception side reads the same parameter.
DEFAULT_HAND_TO_CAMERA: tuple[tuple[float, ...], ...] = (
    (1.0, 0.0, 0.0, 0.07),
    (0.0, 1.0, 0.0, 0.0),
    (0.0, 0.0, 1.0, 0.03),
    (0.0, 0.0, 0.0, 1.0),
)

#: Arm configuration for a scene capture [rad] (panda_joint1..7). Found once by a coverage search
#: (forward kinematics of pybullet_data's Panda URDF, the default :data:`DEFAULT_HAND_TO_CAMERA`
#: and the NFOV_2X2BINNED intrinsics): the arm stands almost upright in the x-z plane of the
#: base, the camera sits at about (0.06, 0.0, 0.962) m and looks 23.5 deg forward of straight
#: down. Its coverage of the 0.512 x 0.512 m workspace of the default cell:
#:
#: * the four table-top corners (z = 0.243) project to u in [85, 234] px, v in [51, 236] px,
#:   at depths 0.695-0.899 m (about 3.3 mm per pixel at the workspace centre);
#: * the four corners of the workspace top (z = 0.435) project to u in [97, 279] px,
#:   v in [19, 268] px, at depths >= 0.519 m (the tallest library object, a 20 cm cylinder,
#:   reaches 0.443 m: still >= 0.51 m away);
#: * the robot's own base shows at u < 54 px, outside the workspace.
#:
#: So the whole workspace volume lies inside the image (>= 19 px from every border) and beyond
#: the 0.5 m minimum range. A straight top-down view cannot do this: it needs the camera
#: >= 0.94 m high over the workspace centre, and pointing straight down the arm reaches only
#: about 0.87 m. Joint 6 stays >= 0.6 rad so that the same numbers are valid on an FR3 (limit
#: 0.5445 rad; joint 4 = -0.86 rad, limit -0.1518 rad). Recompute if the cell or mount changes.
DEFAULT_CAPTURE_JOINTS: tuple[float, ...] = (0.0, -0.67, 0.0, -0.86, 0.0, 0.60, 0.7854)
