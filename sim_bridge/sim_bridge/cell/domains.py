"""Named profiles ("domains") of the simulated cell: its physics, its camera and its push speed.

* ``train``: the cell the training data comes from, exactly the defaults (``CellConfig()``,
  ``CameraConfig()``, the paper's 0.05 m/s push). The shipped dynamics model was trained on it,
  and the PyBullet dynamics baseline (:mod:`sim_bridge.physics_dynamics`) simulates it.
* ``shifted``: a held-out "other cell", the stand-in for a real cell in fine-tuning
  experiments. Its physics and sensor differ from ``train`` in the ways a real cell plausibly
  does, so that a model trained on ``train`` degrades measurably on it:

  - objects grip the fingers more and slide on a slicker table: object lateral friction
    0.4 -> 0.7, table 1.0 -> 0.35 (PyBullet multiplies the two, so object-table friction
    0.4 -> 0.245 while finger-object friction grows 1.75x), spinning friction
    0.002 -> 0.004 m;
  - heavier, unevenly filled objects (a half-full bottle, a box with its contents in one
    corner): mass x 1.8 and the centre of mass moved off the geometric centre by
    (0.4, -0.3, -0.25) of the half extents in the body frame (low, so objects still stand
    stably), which changes how a pushed object turns;
  - a faster push, 0.05 -> 0.15 m/s (less quasi-static: the objects carry momentum and slide
    on after the tool stops);
  - depth noise on (the time-of-flight model of :class:`CameraConfig`) on top of the point
    noise, with sigma = 0.3 mm + 1 mm per m of depth (0.8 mm at the capture pose's 0.5 m):
    with the model's default 1.5 mm base the geometric segmentation split 3-object scenes
    into 4-10 segments (8 seeded scenes), with 0.3 mm it found 3 in all 8.

  Measured (``sqpd generate --domain {train,shifted} --tuples 400 --set known --seed 900``,
  ``sqpd eval dynamics --models sqpdnet,pybullet,static``, all objects): the shipped SQPD-Net's
  position error 0.75 cm on train, 1.09 cm on shifted; symmetry-aware orientation error 2.43
  vs 4.02 deg. A milder physics shift (table 0.5, centre of mass (0.25, -0.2, -0.2), 0.1 m/s)
  raised its position error only ~1/3 (0.94 vs 0.70 cm on ~100 no-cloud tuples of seed 900).

Everything here is data: a :class:`Domain` is frozen and validated, and :func:`domain` looks
one up by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

from sim_bridge.cell.config import CameraConfig, CellConfig
from sqpd_core.planning.trajectory import MotionConfig

__all__ = ["DOMAINS", "Domain", "domain"]


@dataclass(frozen=True)
class Domain:
    """One named cell profile. Validated on construction (``ValueError``)."""

    #: Name of the profile (the key in :data:`DOMAINS`).
    name: str
    #: Layout, physics and scene generation.
    cell: CellConfig
    #: The wrist depth camera.
    camera: CameraConfig
    #: Tool speed along the push line [m/s].
    push_speed: float

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.cell, CellConfig):
            raise ValueError(f"cell must be a CellConfig, got {self.cell!r}")
        if not isinstance(self.camera, CameraConfig):
            raise ValueError(f"camera must be a CameraConfig, got {self.camera!r}")
        if (not isinstance(self.push_speed, int | float) or not math.isfinite(self.push_speed)
                or self.push_speed <= 0.0):
            raise ValueError(f"push_speed must be finite and > 0 [m/s], got {self.push_speed!r}")


#: The profiles by name; see the module docstring.
DOMAINS: MappingProxyType[str, Domain] = MappingProxyType({
    "train": Domain("train", CellConfig(), CameraConfig(), MotionConfig.push_speed),
    "shifted": Domain(
        "shifted",
        CellConfig(
            object_lateral_friction=0.7,
            object_spinning_friction=0.004,
            table_lateral_friction=0.35,
            object_mass_scale=1.8,
            object_com_offset=(0.4, -0.3, -0.25),
        ),
        CameraConfig(depth_noise=True, depth_noise_base=0.0003),
        0.15,
    ),
})


def domain(name: str) -> Domain:
    """The profile called ``name``; ``ValueError`` listing the known names otherwise."""
    try:
        return DOMAINS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown domain {name!r}; known: {', '.join(DOMAINS)}") from None
