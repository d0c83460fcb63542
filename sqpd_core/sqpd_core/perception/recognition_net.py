"""Learned superquadric recognition (appendix C.1): segment in its scene -> one superquadric.

Input. For one segment of a labelled cloud, ``num_points`` 4-D points: x y z and a flag, 1 for
the segment's points and 0 for the scene's other points (appendix C.1). The appendix feeds the
whole cloud; to keep the CPU cost down the context here is the other points within
``context_radius`` (xy) of the segment's centre, and the segment takes up to ``segment_share``
of the points. Coordinates are centred on the segment's xy mean and the table height and scaled
by :data:`~sqpd_core.perception.dgcnn.INPUT_SCALE`.

Network. The DGCNN backbone of :mod:`~sqpd_core.perception.dgcnn` (EdgeConv 64, 64, 128, 256,
k = 20; the flag takes part in the first graph) and its max-pooled global vector, then four MLPs
(``head_channels``, LeakyReLU): position (3, in the centred frame), quaternion (4, normalised,
x y z w), half-extents ``a`` (3, squashed into [size_min, size_max] by a sigmoid) and exponents
``e1, e2`` (``0.2 + 1.5 sigmoid``: always inside [0.2, 1.7]).

Loss (appendix C.1, eqs. 7-9, Gross & Boult). 512 points sampled uniformly on the true surface
are mapped into the predicted body frame, ``x <- R^T (x - t)``, and the loss is the mean squared
radial distance ``||x|| |1 - S(x)^(-e1/2)|`` to the predicted superquadric, in the scaled units.
:func:`torch_signed_radial_distance` is the torch twin of
:func:`sqpd_core.superquadrics.functions.signed_radial_distance` (the same box-norm numerics,
differentiable; the tests hold them equal).

Post-processing (:func:`upright_superquadric`). Every object rests upright on the table: the
class is cylinder when the predicted e2 reaches ``cylinder_e2`` (fitting's threshold), else box;
the shape alignment of appendix C.2 then makes the body z the predicted axis nearest to vertical
(for a cylinder too: every cylinder stands on a cap) with the sizes permuted along, the pose
becomes a pure yaw with its centre at ``table_z + a3``, and the exponents snap to the class's (a
cylinder also gets ``a1 = a2``).

The shipped weights do not separate the classes: trained at this reduced scale they predict
e1 ~ 0.65, e2 ~ 1.1 for boxes and cylinders alike (val class accuracy 0.48 = the share of
cylinders), i.e. a rounded compromise shape that the snap turns into a cylinder. With that, on
the true segments of ``tests/data/push_small`` (499 objects): position error 0.74 cm, Chamfer
distance 0.78 cm; the geometric fit gives 0.37 cm / 0.51 cm on its true segments. About 50 ms
of CPU per cloud of 1-4 objects (p50, one thread, all segments in one batch).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional

from sqpd_core.data.objects import BOX_EXPONENTS, CYLINDER_EXPONENTS, ShapeClass
from sqpd_core.dynamics.checkpoints import ASSETS
from sqpd_core.perception.dgcnn import (
    INPUT_SCALE,
    NEGATIVE_SLOPE,
    DGCNNBackbone,
    read_checkpoint,
    set_threads,
)
from sqpd_core.perception.fitting import FitConfig, FittedSuperquadric
from sqpd_core.superquadrics.functions import EXPONENT_MAX, EXPONENT_MIN, signed_radial_distance

RECOGNITION_FORMAT = "sqpd-recognition"  # checkpoint "format" field
RECOGNITION_VERSION = 1
SHIPPED_RECOGNITION = "recognition_net.pt"  # the shipped weights, in sqpd_core/assets


@dataclass(frozen=True)
class RecNetConfig:
    """Shape of the recognition network."""

    neighbours: int = 20  # k of every EdgeConv graph
    global_dim: int = 512  # width of the max-pooled embedding
    head_channels: tuple[int, ...] = (256, 128)  # hidden widths of each of the four MLPs
    size_min: float = 0.005  # smallest half-extent the size head can give [m]
    size_max: float = 0.2  # largest half-extent [m]

    def __post_init__(self) -> None:
        if self.neighbours < 1 or self.global_dim < 1 or not all(c >= 1
                                                                for c in self.head_channels):
            raise ValueError(f"neighbours, global_dim and head_channels must be >= 1, got "
                             f"{self.neighbours}, {self.global_dim}, {self.head_channels}")
        if not 0 < self.size_min < self.size_max < math.inf:
            raise ValueError(f"need 0 < size_min < size_max [m], got {self.size_min}, "
                             f"{self.size_max}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RecNetConfig:
        values = dict(data)
        values["head_channels"] = tuple(values["head_channels"])
        return cls(**values)


@dataclass(frozen=True)
class RecognitionOutput:
    """Network output for B segments, in the scaled, centred input frame.

    Attributes:
        position: (B, 3) float; quaternion: (B, 4) float, unit, x y z w; sizes: (B, 3) float,
            half-extents; exponents: (B, 2) float, e1 e2 in [0.2, 1.7].
    """

    position: torch.Tensor
    quaternion: torch.Tensor
    sizes: torch.Tensor
    exponents: torch.Tensor


def _mlp(widths: tuple[int, ...]) -> nn.Sequential:
    """Linear layers between ``widths`` with LeakyReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for a, b in zip(widths[:-1], widths[1:], strict=True):
        layers += [nn.Linear(a, b), nn.LeakyReLU(NEGATIVE_SLOPE)]
    return nn.Sequential(*layers[:-1])


class RecognitionNet(nn.Module):
    """(B, 4, N) flagged, centred, scaled points -> :class:`RecognitionOutput`."""

    def __init__(self, config: RecNetConfig) -> None:
        super().__init__()
        self.config = config
        self.backbone = DGCNNBackbone(4, config.neighbours, config.global_dim)
        hidden = (config.global_dim, *config.head_channels)
        self.position = _mlp((*hidden, 3))
        self.quaternion = _mlp((*hidden, 4))
        self.sizes = _mlp((*hidden, 3))
        self.exponents = _mlp((*hidden, 2))

    def forward(self, points: torch.Tensor) -> RecognitionOutput:
        _, feature = self.backbone(points)
        low, high = (self.config.size_min * INPUT_SCALE, self.config.size_max * INPUT_SCALE)
        span = EXPONENT_MAX - EXPONENT_MIN
        return RecognitionOutput(
            position=self.position(feature),
            quaternion=functional.normalize(self.quaternion(feature), dim=-1),
            sizes=low + (high - low) * torch.sigmoid(self.sizes(feature)),
            exponents=EXPONENT_MIN + span * torch.sigmoid(self.exponents(feature)))


def quaternion_matrix(quaternion: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions x y z w -> (..., 3, 3) rotation matrices."""
    x, y, z, w = quaternion.unbind(-1)
    rows = (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y))
    return torch.stack(rows, dim=-1).reshape(*quaternion.shape[:-1], 3, 3)


def torch_signed_radial_distance(points: torch.Tensor, sizes: torch.Tensor,
                                 e1: torch.Tensor, e2: torch.Tensor) -> torch.Tensor:
    """Signed radial distance (eq. 8) of body-frame points, differentiable.

    Box-norm numerics as :func:`sqpd_core.superquadrics.functions.signed_radial_distance`: with
    ``s = max_i |x_i / a_i|`` and ``q = x / (s a)``, ``g = f(q)`` stays in [1, 3] and the distance
    is ``(||q a|| / g^(e1/2)) (s g^(e1/2) - 1)``. Points within 1e-9 of the centre (box norm) are
    treated as lying at that norm.

    Args:
        points: (B, P, 3) float, body frame (any length unit); sizes: (B, 3) half-extents, same
            unit; e1, e2: (B,) exponents in [0.2, 1.7].

    Returns:
        (B, P) float, negative inside, same unit as the points.
    """
    ratio = points / sizes[:, None, :]
    s = ratio.abs().amax(dim=-1).clamp_min(1e-9)
    q = (ratio.abs() / s[..., None]).clamp(1e-9, 1.0)
    e1, e2 = e1[:, None], e2[:, None]
    xy = q[..., 0] ** (2.0 / e2) + q[..., 1] ** (2.0 / e2)
    root = (xy ** (e2 / e1) + q[..., 2] ** (2.0 / e1)) ** (e1 / 2.0)
    ray_length = torch.linalg.vector_norm(q * sizes[:, None, :], dim=-1) / root
    return ray_length * (s * root - 1.0)


def gross_boult_loss(output: RecognitionOutput, surface: torch.Tensor) -> torch.Tensor:
    """Mean squared radial distance of true surface points to the predicted superquadric.

    Args:
        output: the network's prediction for B segments.
        surface: (B, P, 3) float, true surface points in the same (scaled, centred) frame.

    Returns:
        () float (appendix C.1, eq. 9, averaged over the batch too).
    """
    rotation = quaternion_matrix(output.quaternion)  # (B, 3, 3)
    body = (surface - output.position[:, None, :]) @ rotation  # R^T (x - t), row vectors
    distance = torch_signed_radial_distance(body, output.sizes, output.exponents[:, 0],
                                            output.exponents[:, 1])
    return (distance * distance).mean()


@dataclass(frozen=True)
class RecognitionInputConfig:
    """How the 4-D input points of one segment are chosen."""

    num_points: int = 256  # input points per segment
    segment_share: float = 0.75  # at most this fraction is the segment's own points
    context_radius: float = 0.12  # other points within this xy distance are context [m]

    def __post_init__(self) -> None:
        if self.num_points < 2 or not 0 < self.segment_share <= 1:
            raise ValueError(f"need num_points >= 2 and segment_share in (0, 1], got "
                             f"{self.num_points}, {self.segment_share}")
        if not self.context_radius > 0:
            raise ValueError(f"context_radius must be > 0 [m], got {self.context_radius}")


def segment_input(points: np.ndarray, in_segment: np.ndarray, table_z: float,
                  config: RecognitionInputConfig, rng: np.random.Generator
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The network input of one segment (module docstring).

    Args:
        points: (M, 3) float, base frame [m]; in_segment: (M,) bool, the segment (>= 1 point).
        table_z: table height [m]; config: input settings; rng: draws the points.

    Returns:
        ``(inputs, centre)``: (num_points, 4) float32, scaled centred x y z + flag; (3,) float64
        [m], the base-frame centre (segment xy mean, table_z) that was subtracted.
    """
    segment = points[in_segment]
    centre = np.array([*segment[:, :2].mean(axis=0), table_z])
    others = points[~in_segment]
    others = others[np.linalg.norm(others[:, :2] - centre[:2], axis=1) <= config.context_radius]
    own = min(len(segment), int(round(config.segment_share * config.num_points)))
    if not len(others):
        own = config.num_points
    chosen_own = segment[rng.choice(len(segment), own, replace=own > len(segment))]
    rest = config.num_points - own
    chosen_other = others[rng.choice(len(others), rest, replace=rest > len(others))] \
        if rest else others[:0]
    xyz = (np.concatenate([chosen_own, chosen_other]) - centre) * INPUT_SCALE
    flag = np.repeat([1.0, 0.0], [own, rest])[:, None]
    return np.hstack([xyz, flag]).astype(np.float32), centre


def _upright_frame(rotation: np.ndarray, vertical: int) -> np.ndarray:
    """(3, 3) rotation: body z up along ``rotation``'s axis ``vertical`` (sign chosen up), body x
    the horizontal part of the next axis in cyclic order, y = z x x."""
    side = rotation[:, (vertical + 1) % 3].copy()
    side[2] = 0.0
    if np.linalg.norm(side) < 1e-6:  # that axis is vertical too: take the other one
        side = rotation[:, (vertical + 2) % 3].copy()
        side[2] = 0.0
    x = side / np.linalg.norm(side)
    z = np.array([0.0, 0.0, 1.0])
    return np.column_stack([x, np.cross(z, x), z])


def upright_superquadric(position: np.ndarray, rotation: np.ndarray, sizes: np.ndarray,
                         exponents: np.ndarray, table_z: float, shape_class: ShapeClass,
                         snap: bool) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Post-processing of one prediction (module docstring), base frame [m].

    Args:
        position: (3,) centre; rotation: (3, 3) body frame; sizes: (3,) half-extents;
            exponents: (2,) e1 e2; table_z [m]; shape_class: the class decided;
            snap: set the class exponents (and a1 = a2 for a cylinder).

    Returns:
        pose (4, 4) float64 with body z vertical (along the axis of ``rotation`` nearest to
        vertical) and z = table_z + a3, sizes (3,) permuted along, e1, e2.
    """
    vertical = int(np.argmax(np.abs(rotation[2, :])))
    order = [(vertical + 1) % 3, (vertical + 2) % 3, vertical]
    sizes = np.asarray(sizes, dtype=np.float64)[order]
    e1, e2 = float(exponents[0]), float(exponents[1])
    if snap:
        e1, e2 = CYLINDER_EXPONENTS if shape_class is ShapeClass.CYLINDER else BOX_EXPONENTS
        if shape_class is ShapeClass.CYLINDER:
            sizes[:2] = sizes[:2].mean()
    pose = np.eye(4)
    pose[:3, :3] = _upright_frame(np.asarray(rotation, dtype=np.float64), vertical)
    pose[:3, 3] = (position[0], position[1], table_z + sizes[2])
    return pose, sizes, e1, e2


@dataclass(frozen=True)
class RecognizerConfig:
    """Inference settings of :class:`LearnedRecognizer`."""

    inputs: RecognitionInputConfig = RecognitionInputConfig()
    cylinder_e2: float = FitConfig().cylinder_e2  # a predicted e2 at or above: cylinder [-]
    snap: bool = True  # class exponents (appendix C.2)
    min_segment_points: int = 4  # smaller segments are skipped (as fit_objects does)
    seed: int = 0  # of the input points, drawn anew per cloud with this seed


@dataclass(frozen=True, eq=False)
class LearnedRecognizer:
    """One superquadric per labelled segment by the network; the output of ``fit_objects``.

    Attributes:
        net: the trained network (eval mode); config: inference settings.
    """

    net: RecognitionNet
    config: RecognizerConfig = RecognizerConfig()

    def recognise(self, points: np.ndarray, labels: np.ndarray, table_z: float
                  ) -> list[FittedSuperquadric]:
        """Like :func:`~sqpd_core.perception.fitting.fit_objects`: (M, 3) base-frame points
        [m], (M,) labels (0 = none), table height [m] -> fits in increasing label order;
        ``fit_error`` is the mean |radial distance| of the segment's points [m]."""
        points = np.asarray(points, dtype=np.float64)
        labels = np.asarray(labels)
        if points.ndim != 2 or points.shape[1] != 3 or labels.shape != (len(points),):
            raise ValueError(f"expected (M, 3) points and (M,) labels, got {points.shape} and "
                             f"{labels.shape}")
        ids = [i for i in np.unique(labels[labels > 0])
               if np.count_nonzero(labels == i) >= self.config.min_segment_points]
        if not ids:
            return []
        rng = np.random.default_rng(self.config.seed)
        inputs, centres = zip(*(segment_input(points, labels == i, table_z, self.config.inputs,
                                              rng) for i in ids), strict=True)
        with torch.inference_mode():
            out = self.net(torch.from_numpy(np.stack(inputs)).transpose(1, 2))
        rotations = quaternion_matrix(out.quaternion).numpy().astype(np.float64)
        fits = []
        for k, label in enumerate(ids):
            segment = points[labels == label]
            position = out.position[k].numpy() / INPUT_SCALE + centres[k]
            predicted = out.sizes[k].numpy().astype(np.float64) / INPUT_SCALE
            exponents = out.exponents[k].numpy().astype(np.float64)
            shape_class = ShapeClass.CYLINDER if exponents[1] >= self.config.cylinder_e2 \
                else ShapeClass.BOX
            pose, sizes, e1, e2 = upright_superquadric(position, rotations[k], predicted,
                                                       exponents, table_z, shape_class,
                                                       self.config.snap)
            error = np.abs(signed_radial_distance(segment, sizes, e1, e2, pose))
            fits.append(FittedSuperquadric(pose=pose, sizes=sizes, e1=e1, e2=e2,
                                           shape_class=shape_class,
                                           fit_error=float(error.mean())))
        return fits


def recognition_payload(net: RecognitionNet, inputs: RecognitionInputConfig,
                        provenance: Mapping[str, Any]) -> dict[str, Any]:
    """The checkpoint dict of a recognition network (loadable with ``weights_only=True``)."""
    return {"format": RECOGNITION_FORMAT, "version": RECOGNITION_VERSION,
            "net_config": asdict(net.config), "input_config": asdict(inputs),
            "input_scale": INPUT_SCALE, "state_dict": net.state_dict(),
            "provenance": dict(provenance)}


def load_recognizer(path: str | Path | None = None, *, num_threads: int | None = None,
                    **config: Any) -> LearnedRecognizer:
    """A :class:`LearnedRecognizer` from a checkpoint of :func:`recognition_payload`, with the
    input settings it was trained with and ``config`` (other :class:`RecognizerConfig` fields).

    Args:
        path: the checkpoint; None = the shipped ``assets/recognition_net.pt``.
        num_threads: if given, torch threads for inference (process-wide); 0 = every usable CPU.

    Raises:
        ValueError: not a recognition checkpoint, or an unsupported version or input scale.
    """
    data = read_checkpoint(ASSETS / SHIPPED_RECOGNITION if path is None else Path(path),
                           RECOGNITION_FORMAT, RECOGNITION_VERSION, "recognition")
    set_threads(num_threads)
    net = RecognitionNet(RecNetConfig.from_dict(data["net_config"]))
    net.load_state_dict(data["state_dict"])
    inputs = RecognitionInputConfig(**data["input_config"])
    return LearnedRecognizer(net.eval(), RecognizerConfig(inputs=inputs, **config))
