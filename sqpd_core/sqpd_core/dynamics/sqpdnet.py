"""SQPD-Net, its non-equivariant baseline, and the DynamicsModel backend that runs either.

Network (appendix C.2, layer sizes of the authors' checkpoint); every MLP has
LeakyReLU(0.2) *between* its Linear layers and none after the last:

* action encoder 5 -> 64 -> 128 -> 256;
* ego encoder F -> 64 -> 128 -> 256 (F = :data:`~sqpd_core.dynamics.features.FEATURE_DIM`);
* scene encoder: pointwise F -> 64 -> 128 -> 256 (no bias) on every object column (the ego's
  own column included), padding set to -inf, max-pool over objects, then 256 -> 256 -> 256 ->
  256;
* two heads on ``[ego, scene, action]`` (768): 256 -> 256 -> 128 -> 128 -> 64 -> 64 -> 2:
  position ``(dx, dy)`` and orientation ``(cos, sin)``, L2-normalised, ``dtheta = atan2(sin,
  cos)``.

:class:`SQPDNet` reads object-frame features (SE(2)-equivariant); :class:`MLPDynamics` is the same
set network (hence the same parameter count and permutation invariance) reading world-frame
features, so the frame is the only difference in the comparison. Inputs are standardised and the
position output de-standardised by :class:`Normalization` (training-split statistics), so the
networks see O(1) numbers while losses and predictions are in metres.

Checkpoints are plain ``torch.save`` dicts of tensors and primitives (``torch.load(...,
weights_only=True)`` loads them): format tag, model kind, network config, state dict,
normalisation tensors and provenance (command, seed, data, commit, date).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn
from torch.nn.functional import normalize

from sqpd_core.dynamics.features import (
    ACTION_DIM,
    FEATURE_DIM,
    VALID,
    EgoBatch,
    FeatureFrame,
    SceneFeatures,
    apply_motion,
    encode_scene,
    shape_class_from_exponents,
)
from sqpd_core.dynamics.interface import ObjectSet, PushBatch
from sqpd_core.dynamics.registry import DEFAULT_PRECISION, DEVICES, PRECISIONS
from sqpd_core.provenance import atomic_output
from sqpd_core.superquadrics.symmetry import VERTICAL_TOL_DEG, shape_symmetry

__all__ = [
    "CHECKPOINT_FORMAT",
    "MODEL_CLASSES",
    "LearnedDynamics",
    "MLPDynamics",
    "NetConfig",
    "Normalization",
    "PushDynamicsNet",
    "SQPDNet",
    "build_net",
    "checkpoint_payload",
    "load_model",
    "predict_deltas",
    "predict_scene_motion",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "sqpd-dynamics"
CHECKPOINT_VERSION = 1
MIN_FEATURE_STD = 0.02  # floor of input standard deviations (m or unitless): constant features
MIN_DELTA_STD = 1e-3  # floor of the position-label standard deviation (m)
# Inference precision (PRECISIONS, owned by the torch-free registry). 'auto' (the default) is
# bfloat16 where the device runs it natively, else float32 (what the equivariance tests check).
# bfloat16 runs the Linear layers under autocast (fp32 accumulation): ~3x faster where the CPU
# has native bf16 (AVX512-BF16 / AMX), slower where it has not; outputs differ from float32 by
# ~0.5 % relative.


@dataclass(frozen=True)
class NetConfig:
    """Layer sizes of the push dynamics networks (defaults: the paper / reference checkpoint).

    Attributes:
        feature_dim: width of one object column (validity, position, 6-D rotation, shape).
        action_dim: width of the push encoding.
        encoder_dims: hidden and output widths of the action, ego and pointwise encoders.
        scene_mlp_dims: widths of the MLP after the max-pool.
        head_dims: hidden widths of the position and orientation heads.
        negative_slope: LeakyReLU slope between layers.
    """

    feature_dim: int = FEATURE_DIM
    action_dim: int = ACTION_DIM
    encoder_dims: tuple[int, ...] = (64, 128, 256)
    scene_mlp_dims: tuple[int, ...] = (256, 256, 256)
    head_dims: tuple[int, ...] = (256, 256, 128, 128, 64, 64)
    negative_slope: float = 0.2

    def __post_init__(self) -> None:
        for name in ("encoder_dims", "scene_mlp_dims", "head_dims"):
            dims = getattr(self, name)
            if not dims or any(int(d) < 1 for d in dims):
                raise ValueError(f"{name}: expected a non-empty tuple of widths >= 1, got {dims}")
            object.__setattr__(self, name, tuple(int(d) for d in dims))
        if self.feature_dim != FEATURE_DIM or self.action_dim != ACTION_DIM:
            raise ValueError(
                f"feature_dim/action_dim must be {FEATURE_DIM}/{ACTION_DIM} (the encoding of "
                f"sqpd_core.dynamics.features), got {self.feature_dim}/{self.action_dim}"
            )
        if self.negative_slope < 0.0:
            raise ValueError(f"negative_slope: expected >= 0, got {self.negative_slope}")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists for the widths) for a weights-only checkpoint."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> NetConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        unknown = set(data) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"net config: unknown keys {sorted(unknown)}")
        values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                                  for k, v in data.items()}
        return cls(**values)


def _mlp(dims: tuple[int, ...], slope: float, bias: bool = True) -> nn.Sequential:
    """Linear layers ``dims[0] -> ... -> dims[-1]`` with LeakyReLU between (not after) them."""
    layers: list[nn.Module] = []
    for i, (d_in, d_out) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
        if i:
            layers.append(nn.LeakyReLU(slope, inplace=True))  # on its Linear's fresh output
        layers.append(nn.Linear(d_in, d_out, bias=bias))
    return nn.Sequential(*layers)


class PushDynamicsNet(nn.Module):
    """The encoders, max-pooled scene encoder and two heads shared by both models."""

    kind: ClassVar[str]
    frame: ClassVar[FeatureFrame]

    def __init__(self, config: NetConfig | None = None) -> None:
        super().__init__()
        self.config = config or NetConfig()
        c = self.config
        width = c.encoder_dims[-1]
        self.action_encoder = _mlp((c.action_dim, *c.encoder_dims), c.negative_slope)
        self.ego_encoder = _mlp((c.feature_dim, *c.encoder_dims), c.negative_slope)
        self.object_encoder = _mlp((c.feature_dim, *c.encoder_dims), c.negative_slope, bias=False)
        self.scene_mlp = _mlp((width, *c.scene_mlp_dims), c.negative_slope)
        joint = 2 * width + c.scene_mlp_dims[-1]
        self.position_head = _mlp((joint, *c.head_dims, 2), c.negative_slope)
        self.orientation_head = _mlp((joint, *c.head_dims, 2), c.negative_slope)

    def forward(
        self, ego: torch.Tensor, objects: torch.Tensor, object_mask: torch.Tensor,
        action: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Planar motion of B egos from standardised inputs.

        Args:
            ego: (B, F) float32 standardised ego encodings.
            objects: (B, M, F) float32 standardised object columns of each ego's scene.
            object_mask: (B, M) bool, True for real columns (each row has at least one).
            action: (B, 5) float32 standardised push encodings.

        Returns:
            position: (B, 2) float32 standardised ``(dx, dy)`` (see :class:`Normalization`).
            direction: (B, 2) float32 unit ``(cos dtheta, sin dtheta)``.
        """
        pointwise = self.object_encoder(objects)
        pointwise = pointwise.masked_fill(~object_mask[..., None], float("-inf"))
        scene = self.scene_mlp(pointwise.amax(dim=1))
        joint = torch.cat([self.ego_encoder(ego), scene, self.action_encoder(action)], dim=-1)
        direction = normalize(self.orientation_head(joint), dim=-1)
        return self.position_head(joint), direction


class SQPDNet(PushDynamicsNet):
    """SQPD-Net: the SE(2)-equivariant model (object-frame inputs, motion in the aligned body
    frame, composed as ``T' = T @ [[Rot(z, dtheta), (dx, dy, 0)], [0, 1]]``)."""

    kind = "sqpdnet"
    frame = FeatureFrame.OBJECT


class MLPDynamics(PushDynamicsNet):
    """Non-equivariant baseline: the same network on world-frame inputs, predicting each
    object's base-frame xy displacement and yaw change (about world z through its origin)."""

    kind = "mlp"
    frame = FeatureFrame.WORLD


MODEL_CLASSES: dict[str, type[PushDynamicsNet]] = {"sqpdnet": SQPDNet, "mlp": MLPDynamics}


def build_net(kind: str, config: NetConfig | None = None) -> PushDynamicsNet:
    """A freshly initialised network of ``kind`` ('sqpdnet' or 'mlp')."""
    try:
        return MODEL_CLASSES[kind](config)
    except KeyError:
        known = sorted(MODEL_CLASSES)
        raise ValueError(f"unknown model {kind!r}; expected one of {known}") from None


@dataclass(frozen=True)
class Normalization:
    """Per-feature standardisation of the network inputs and the position output.

    All attributes are float32 torch tensors: ``ego_*`` (F,), ``object_*`` (F,) (object columns,
    own column included), ``action_*`` (5,), ``delta_*`` (2,) in metres (the position label
    ``(dx, dy)``). The validity flag is never rescaled (mean 0, std 1).
    """

    ego_mean: torch.Tensor
    ego_std: torch.Tensor
    object_mean: torch.Tensor
    object_std: torch.Tensor
    action_mean: torch.Tensor
    action_std: torch.Tensor
    delta_mean: torch.Tensor
    delta_std: torch.Tensor

    @classmethod
    def identity(cls) -> Normalization:
        """No rescaling at all (for untrained networks and tests)."""
        zeros, ones = torch.zeros, torch.ones
        return cls(zeros(FEATURE_DIM), ones(FEATURE_DIM), zeros(FEATURE_DIM), ones(FEATURE_DIM),
                   zeros(ACTION_DIM), ones(ACTION_DIM), zeros(2), ones(2))

    @classmethod
    def fit(cls, batch: EgoBatch, delta: torch.Tensor) -> Normalization:
        """Statistics of a (training) set of egos.

        Args:
            batch: the B egos of the training split (un-augmented).
            delta: (B, 2) float32 position labels (m) of those egos.
        """
        if batch.ego.shape[0] < 2:
            raise ValueError("normalisation needs at least 2 ego samples")

        def stats(x: torch.Tensor, floor: float, flag: bool) -> tuple[torch.Tensor, torch.Tensor]:
            mean, std = x.mean(dim=0), x.std(dim=0).clamp_min(floor)
            if flag:
                mean[VALID], std[VALID] = 0.0, 1.0
            return mean, std

        return cls(*stats(batch.ego, MIN_FEATURE_STD, True),
                   *stats(batch.objects[batch.object_mask], MIN_FEATURE_STD, True),
                   *stats(batch.action, MIN_FEATURE_STD, False),
                   *stats(delta, MIN_DELTA_STD, False))

    def to(self, device: torch.device | str) -> Normalization:
        """The same statistics on ``device``."""
        return Normalization(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    def to_dict(self) -> dict[str, torch.Tensor]:
        """Name -> tensor, for a weights-only checkpoint."""
        return {f.name: getattr(self, f.name).clone() for f in fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, torch.Tensor]) -> Normalization:
        """Inverse of :meth:`to_dict`."""
        return cls(**{f.name: torch.as_tensor(data[f.name], dtype=torch.float32)
                      for f in fields(cls)})


def predict_deltas(
    net: PushDynamicsNet, normalization: Normalization, batch: EgoBatch
) -> tuple[torch.Tensor, torch.Tensor]:
    """Run ``net`` on raw (unstandardised) ego inputs: the one forward path of training and use.

    Returns:
        position: (B, 2) float32 ``(dx, dy)`` (m) in the model's frame.
        direction: (B, 2) float32 unit ``(cos dtheta, sin dtheta)``.
    """
    n = normalization
    position, direction = net(
        (batch.ego - n.ego_mean) / n.ego_std,
        (batch.objects - n.object_mean) / n.object_std,
        batch.object_mask,
        (batch.action - n.action_mean) / n.action_std,
    )
    return position * n.delta_std + n.delta_mean, direction


def native_bfloat16(device: str) -> bool:
    """Whether ``device`` ('cpu' or 'cuda') computes bfloat16 natively (CPU: oneDNN's check for
    AVX512-BF16 / AMX; CUDA: compute capability >= 8)."""
    if device == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    return bool(torch.backends.mkldnn.is_available()
                and torch.ops.mkldnn._is_mkldnn_bf16_supported())


def resolve_precision(precision: str, device: str = "cpu") -> str:
    """The precision ``precision`` stands for on ``device``: 'auto' becomes 'bfloat16' where
    :func:`native_bfloat16`, else 'float32'; the others stay as they are."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {PRECISIONS}, got {precision!r}")
    if precision == "auto":
        return "bfloat16" if native_bfloat16(device) else "float32"
    return precision


def resolve_device(device: str) -> str:
    """Check that ``device`` is one of :data:`DEVICES` and usable by this torch."""
    if device not in DEVICES:
        raise ValueError(f"device: expected one of {DEVICES}, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda': torch sees no CUDA device here "
                         f"(torch {torch.__version__}); use device 'cpu'")
    return device


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def predict_scene_motion(
    net: PushDynamicsNet,
    normalization: Normalization,
    features: SceneFeatures,
    *,
    precision: str = "float32",
) -> NDArray[np.float64]:
    """Planar motion of every real object of K encoded scenes, in one forward pass.

    Args:
        net: the network, on the device where it runs ('cpu' or 'cuda').
        normalization: its statistics, on the same device.
        features: the encoded scenes (CPU tensors; moved to the network's device here).
        precision: 'float32' or 'bfloat16' (:func:`resolve_precision` turns 'auto' into one).

    Returns:
        (K, N, 3) float64 ``(dx (m), dy (m), dtheta (rad))`` in the model's frame; NaN for
        padding.
    """
    if precision not in PRECISIONS or precision == "auto":
        raise ValueError(f"precision: expected 'float32' or 'bfloat16', got {precision!r}")
    bf16 = precision == "bfloat16"
    device = next(net.parameters()).device
    egos = features.egos()
    if device.type != "cpu":
        egos = EgoBatch(egos.ego.to(device), egos.objects.to(device),
                        egos.object_mask.to(device), egos.action.to(device))
    rows = egos.ego.shape[0]
    if bf16:  # a few batch shapes only: see bucket_rows
        egos = _pad_rows(egos, bucket_rows(rows))
    with torch.inference_mode():
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            position, direction = predict_deltas(net, normalization, egos)
        position, direction = position[:rows].double(), direction[:rows].double()
        dtheta = torch.atan2(direction[:, 1], direction[:, 0])
        motion = torch.cat([position, dtheta[:, None]], dim=1).cpu().numpy()
    out = np.full((*features.mask.shape, 3), np.nan)
    out[features.mask.numpy()] = motion
    return out


def bucket_rows(rows: int) -> int:
    """The batch size ``rows`` egos are padded to under bfloat16: ``rows`` up to 64, above it
    the next multiple of a quarter of the power of two below it (at most 25 % padding, at most
    4 sizes per doubling).

    Why: oneDNN builds and keeps bfloat16 kernels per input shape. A planner's requests have a
    different K almost every call, and a server that ran them unpadded grew by ~30 MB per
    task trial (353 -> 935 MB RSS over a 30-minute soak; 296 -> 1305 MB after 300 in-process
    calls of random K, flat for float32 or a fixed K). Each batch size kept costs ~9 MB, so
    the sizes must be few: with these buckets the same 300 calls end at ~450 MB, and the growth
    stops once every bucket has been seen.
    """
    if rows <= 64:
        return rows
    step = 1 << (rows.bit_length() - 3)
    return -(-rows // step) * step


def _pad_rows(egos: EgoBatch, rows: int) -> EgoBatch:
    """``egos`` with copies of its first row appended up to ``rows`` (outputs of the copies
    are dropped; every row is computed on its own, so the real rows are unchanged)."""
    extra = rows - egos.ego.shape[0]
    if extra <= 0:
        return egos

    def pad(t: torch.Tensor) -> torch.Tensor:
        return torch.cat([t, t[:1].expand(extra, *t.shape[1:])])

    return EgoBatch(pad(egos.ego), pad(egos.objects), pad(egos.object_mask), pad(egos.action))


class LearnedDynamics:
    """A trained :class:`SQPDNet` or :class:`MLPDynamics` behind the DynamicsModel protocol.

    Shape classes come from the objects' exponents (:func:`shape_class_from_exponents`); the
    K x N egos of a call go through the network in a single forward pass.
    """

    def __init__(
        self,
        net: PushDynamicsNet,
        normalization: Normalization,
        *,
        precision: str = "float32",
        device: str = "cpu",
        provenance: Mapping[str, Any] | None = None,
        still_round_spin: bool = False,
    ) -> None:
        """
        Args:
            net: the network (moved to ``device``, switched to eval mode).
            normalization: its training-split statistics.
            precision: inference precision, one of :data:`PRECISIONS` ('auto' is resolved
                here; :attr:`precision` is the one used). float32 by default: a network built
                in code (the equivariance study) is checked exactly; loaded checkpoints default
                to :data:`DEFAULT_PRECISION` (:func:`load_model`).
            device: 'cpu' or 'cuda' (:data:`DEVICES`).
            provenance: where the weights came from (checkpoint metadata), for reports.
            still_round_spin: predict no turn about the vertical for an object that every such
                turn leaves unchanged (an upright round cylinder). Set for networks trained with
                the 'symmetric' orientation loss, which gives that turn no target: their output
                there is arbitrary, and no turn is the prediction that describes the same shape.
        """
        self.still_round_spin = still_round_spin
        self.device = resolve_device(device)
        self.precision = resolve_precision(precision, self.device)
        self.net = net.to(self.device).eval()
        self.normalization = normalization.to(self.device)
        self.provenance = dict(provenance or {})
        self.name = net.kind

    def predict(self, poses: np.ndarray, objects: ObjectSet, push: PushBatch) -> np.ndarray:
        """One push step for K scenes (see :class:`~sqpd_core.dynamics.interface.DynamicsModel`).

        Args:
            poses: (K, N, 4, 4) float64 current object poses, base frame.
            objects: the N shapes (sizes along the body axes of ``poses``, e1, e2).
            push: K pushes, base frame.

        Returns:
            (K, N, 4, 4) float64 poses after the push, base frame, in the same body frames as
            ``poses`` (so they stay paired with ``objects.sizes``).
        """
        poses = np.asarray(poses, dtype=np.float64)
        n = objects.num_objects
        if poses.ndim != 4 or poses.shape[1:] != (n, 4, 4):
            raise ValueError(f"poses: expected (K, {n}, 4, 4), got {poses.shape}")
        k = poses.shape[0]
        shape_class = shape_class_from_exponents(objects.e1, objects.e2)
        exponents = np.stack([objects.e1, objects.e2], axis=-1)
        features, aligned = encode_scene(
            poses,
            np.broadcast_to(objects.sizes, (k, n, 3)),
            np.broadcast_to(exponents, (k, n, 2)),
            np.broadcast_to(shape_class, (k, n)),
            push.start,
            push.yaw,
            objects.table_z,
            frame=self.net.frame,
        )
        motion = predict_scene_motion(self.net, self.normalization, features,
                                      precision=self.precision)
        if self.still_round_spin:
            motion[..., 2] = np.where(_round_about_vertical(objects, poses), 0.0, motion[..., 2])
        return apply_motion(aligned, motion, self.net.frame)


def _round_about_vertical(objects: ObjectSet, poses: np.ndarray) -> NDArray[np.bool_]:
    """(K, N) bool: the object is unchanged by every turn about the world vertical in its pose
    (yaw symmetry order 0 of :func:`~sqpd_core.superquadrics.symmetry.yaw_symmetry_order`).

    Args:
        objects: the N shapes.
        poses: (K, N, 4, 4) float64 poses, base frame.
    """
    out = np.zeros(poses.shape[:2], dtype=bool)
    for i in range(objects.num_objects):
        symmetry = shape_symmetry(objects.sizes[i], float(objects.e1[i]), float(objects.e2[i]))
        axes = symmetry.continuous_axes
        if len(axes) >= 2:
            out[:, i] = True
        elif axes:  # the continuous axis near vertical (as yaw_symmetry_order)
            out[:, i] = np.abs(poses[:, i, 2, axes[0]]) >= np.cos(np.radians(VERTICAL_TOL_DEG))
    return out


def checkpoint_payload(
    net: PushDynamicsNet, normalization: Normalization, provenance: Mapping[str, Any]
) -> dict[str, Any]:
    """The self-contained, weights-only-loadable description of a trained model."""
    return {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "model": net.kind,
        "net_config": net.config.to_dict(),
        "state_dict": {k: v.detach().clone() for k, v in net.state_dict().items()},
        "normalization": normalization.to_dict(),
        "provenance": dict(provenance),
    }


def save_checkpoint(path: Path, payload: Mapping[str, Any]) -> Path:
    """Write a checkpoint dict with :func:`~sqpd_core.provenance.atomic_output` (a killed
    writer never leaves half a checkpoint); returns ``path``."""
    path = Path(path)
    with atomic_output(path) as tmp:
        torch.save(dict(payload), tmp)
    return path


def load_model(
    path: str | Path,
    *,
    precision: str = DEFAULT_PRECISION,
    num_threads: int | None = None,
    device: str = "cpu",
    expected_kind: str | None = None,
) -> LearnedDynamics:
    """Load a checkpoint written by :func:`save_checkpoint` (``weights_only=True``).

    Args:
        path: checkpoint file (``best.pt`` / ``last.pt`` of a training run).
        precision: inference precision, one of :data:`PRECISIONS` (default
            :data:`DEFAULT_PRECISION`).
        num_threads: if given, ``torch.set_num_threads`` (process-wide) for inference; 0 = every
            CPU this process may use (:func:`usable_cpus`).
        device: 'cpu' or 'cuda'.
        expected_kind: if given, the model kind the caller asked for ('sqpdnet' / 'mlp').

    Raises:
        ValueError: not a dynamics checkpoint, unsupported version, the wrong model kind, a
            negative thread count, or an unusable device.
    """
    data = torch.load(Path(path), map_location="cpu", weights_only=True)
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not an sqpd dynamics checkpoint")
    if data.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path}: checkpoint version {data.get('version')} is not supported "
                         f"(expected {CHECKPOINT_VERSION})")
    if expected_kind is not None and data["model"] != expected_kind:
        raise ValueError(f"{path}: holds a {data['model']!r} model, not {expected_kind!r}")
    if num_threads is not None:
        if int(num_threads) < 0:
            raise ValueError(f"num_threads: expected >= 0 (0 = every usable CPU), "
                             f"got {num_threads}")
        torch.set_num_threads(int(num_threads) or usable_cpus())
    net = build_net(data["model"], NetConfig.from_dict(data["net_config"]))
    net.load_state_dict(data["state_dict"])
    provenance = data.get("provenance") or {}
    symmetric = provenance.get("train_config", {}).get("orientation_loss") == "symmetric"
    return LearnedDynamics(net, Normalization.from_dict(data["normalization"]),
                           precision=precision, device=device, provenance=provenance,
                           still_round_spin=symmetric)
