"""The cell's geometry: the one owner of the table height, the workspace box, the push length and
the nominal wrist-camera mount.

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
