"""Learned instance segmentation (appendix C.1): DGCNN with a Hungarian-matched loss.

Network. A dynamic graph CNN: four EdgeConv layers (64, 64, 128, 256 channels), each on the
k = 20 nearest neighbours of every point in the *current* feature space (the graph is rebuilt at
every layer), edge feature [x_j - x_i, x_i] -> 1x1 linear -> max over the k neighbours -> batch
norm -> LeakyReLU(0.2). The concatenated 512 local channels go through a 1x1 linear to a
``global_dim`` embedding, max-pooled over the points; the per-point head reads [local, global]
and gives logits over ``1 + num_slots`` classes: slot 0 is "no object" (the noisy table points
the preprocessing's height cut leaves), slots 1..S are interchangeable object instances.

CPU cost: the EdgeConv linear ``W [x_j - x_i; x_i] = W_a x_j + (W_b - W_a) x_i`` is evaluated on
the N points and gathered, never on the N k edges, and only its first term depends on j, so the
max over neighbours is taken of ``W_a x_j`` alone. DGCNN normalises and activates every edge
before the max; LeakyReLU is monotone, so activating after the max gives the same values, and the
batch norm moves after the max (per channel; it no longer sees the spread over neighbours). This
made a training step about 3x cheaper on this CPU.

Loss. The instance slots carry no meaning, so the loss must not depend on which slot an object
lands in: per cloud, the ground-truth objects are matched one-to-one to object slots by the
Hungarian algorithm (``scipy.optimize.linear_sum_assignment``) on the cost "mean negative
log-probability of object j's points in slot s", then the usual per-point cross entropy is taken
with the matched targets. The "no object" class is not permuted.

Inference (:class:`LearnedSegmenter`). The cloud is centred (its xy mean and the table height
subtracted) and scaled by :data:`INPUT_SCALE`; a seeded subsample of ``num_points`` points goes
through the net; each point takes the arg-max class, then the majority label of its
``vote_neighbours`` nearest neighbours (the neighbour-vote clean-up); segments with fewer than
``min_segment_points`` subsample points become "no object"; every input point takes the label of
its nearest subsample point; objects are numbered 1..K by their first point.

Measured with the shipped weights (``assets/dgcnn_segmentation.pt``, trained for 1250 steps of
8 clouds, see ``assets/README.md``): mIoU 0.70, object count right in 0.68 of the 200 clouds of
``tests/data/push_small`` (one object 0.99, four 0.53); 0.69 / 0.59 on the first 200 of
``data/test_unknown``, where the geometric segmenter scores 0.93 / 0.92
(``scripts/perception_on_tuples.py``). About 60 ms of CPU per cloud (one thread, p50).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from torch import nn
from torch.nn import functional

from sqpd_core.cell import CellGeometry
from sqpd_core.dynamics.checkpoints import ASSETS
from sqpd_core.dynamics.sqpdnet import usable_cpus

SEGMENTATION_FORMAT = "sqpd-segmentation"  # checkpoint "format" field
SEGMENTATION_VERSION = 1
SHIPPED_SEGMENTATION = "dgcnn_segmentation.pt"  # the shipped weights, in sqpd_core/assets
INPUT_SCALE = 10.0  # network input = centred base-frame coordinates [m] times this [1/m]
EDGE_CHANNELS = (64, 64, 128, 256)  # EdgeConv widths (appendix C.1)
NEGATIVE_SLOPE = 0.2  # LeakyReLU


@dataclass(frozen=True)
class SegNetConfig:
    """Shape of the segmentation network."""

    in_channels: int = 3  # x y z
    neighbours: int = 20  # k of every EdgeConv graph
    global_dim: int = 512  # width of the max-pooled scene embedding
    head_channels: tuple[int, ...] = (256, 128)  # per-point head widths before the logits
    num_slots: int = 4  # object instance slots (the most objects one cloud can hold)

    def __post_init__(self) -> None:
        if self.in_channels < 1 or self.neighbours < 1 or self.global_dim < 1:
            raise ValueError(f"in_channels, neighbours and global_dim must be >= 1, got "
                             f"{self.in_channels}, {self.neighbours}, {self.global_dim}")
        if self.num_slots < 1 or not all(c >= 1 for c in self.head_channels):
            raise ValueError(f"num_slots and head_channels must be >= 1, got {self.num_slots}, "
                             f"{self.head_channels}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SegNetConfig:
        values = dict(data)
        values["head_channels"] = tuple(values["head_channels"])
        return cls(**values)


def knn_indices(features: torch.Tensor, k: int) -> torch.Tensor:
    """Indices of each point's k nearest points (itself included) in feature space.

    Args:
        features: (B, C, N) float.
        k: neighbours, capped at N.

    Returns:
        (B, N, k) int64 indices into the N points.
    """
    inner = features.transpose(1, 2) @ features  # (B, N, N)
    square = (features * features).sum(dim=1)  # (B, N)
    negative_distance = 2 * inner - square[:, :, None] - square[:, None, :]
    return negative_distance.topk(min(k, features.shape[-1]), dim=-1).indices


class EdgeConv(nn.Module):
    """One EdgeConv layer: LeakyReLU(BN(max over neighbours j of W [x_j - x_i; x_i]))."""

    def __init__(self, in_channels: int, out_channels: int, neighbours: int) -> None:
        super().__init__()
        self.neighbours = neighbours
        self.neighbour_weight = nn.Conv1d(in_channels, out_channels, 1, bias=False)  # W_a
        self.centre_weight = nn.Conv1d(in_channels, out_channels, 1, bias=False)  # W_b - W_a
        self.norm = nn.BatchNorm1d(out_channels)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """(B, C_in, N) -> (B, C_out, N)."""
        batch, _, n = features.shape
        index = knn_indices(features, self.neighbours)  # (B, N, k)
        projected = self.neighbour_weight(features).transpose(1, 2)  # (B, N, C_out)
        channels = projected.shape[-1]
        flat = (index + torch.arange(batch, device=index.device)[:, None, None] * n).reshape(-1)
        gathered = projected.reshape(batch * n, channels)[flat].reshape(batch, n, -1, channels)
        edges = gathered.max(dim=2).values.transpose(1, 2) + self.centre_weight(features)
        return functional.leaky_relu(self.norm(edges), NEGATIVE_SLOPE)


class DGCNNBackbone(nn.Module):
    """The four EdgeConv layers and the max-pooled global embedding."""

    def __init__(self, in_channels: int, neighbours: int, global_dim: int) -> None:
        super().__init__()
        widths = (in_channels, *EDGE_CHANNELS)
        self.edge_convs = nn.ModuleList(EdgeConv(a, b, neighbours)
                                        for a, b in zip(widths[:-1], widths[1:], strict=True))
        self.embed = nn.Sequential(nn.Conv1d(sum(EDGE_CHANNELS), global_dim, 1, bias=False),
                                   nn.BatchNorm1d(global_dim), nn.LeakyReLU(NEGATIVE_SLOPE))

    def forward(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, C_in, N) -> local features (B, 512, N) and the global vector (B, global_dim)."""
        layers = []
        features = points
        for conv in self.edge_convs:
            features = conv(features)
            layers.append(features)
        local = torch.cat(layers, dim=1)
        return local, self.embed(local).amax(dim=-1)


def pointwise_mlp(widths: tuple[int, ...]) -> nn.Sequential:
    """1x1 convolutions between ``widths``, BN + LeakyReLU after all but the last."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:], strict=True)):
        last = i == len(widths) - 2
        layers.append(nn.Conv1d(a, b, 1, bias=last))
        if not last:
            layers += [nn.BatchNorm1d(b), nn.LeakyReLU(NEGATIVE_SLOPE)]
    return nn.Sequential(*layers)


class SegmentationNet(nn.Module):
    """DGCNN instance segmentation: (B, 3, N) centred, scaled points -> (B, 1 + S, N) logits."""

    def __init__(self, config: SegNetConfig) -> None:
        super().__init__()
        self.config = config
        self.backbone = DGCNNBackbone(config.in_channels, config.neighbours, config.global_dim)
        self.head = pointwise_mlp((sum(EDGE_CHANNELS) + config.global_dim,
                                   *config.head_channels, 1 + config.num_slots))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        local, global_feature = self.backbone(points)
        repeated = global_feature[:, :, None].expand(-1, -1, local.shape[-1])
        return self.head(torch.cat([local, repeated], dim=1))


def match_slots(log_probs: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Target class of every point after matching true objects to object slots (Hungarian).

    Args:
        log_probs: (1 + S, N) float, per-point log-probabilities of the classes.
        labels: (N,) int, 0 = no object, i >= 1 = object i (any ids, at most S objects).

    Returns:
        (N,) int64 target class: 0 for no object, the matched slot (1..S) for an object's point.

    Raises:
        ValueError: if the cloud holds more objects than slots.
    """
    ids = np.unique(labels[labels > 0])
    slots = log_probs.shape[0] - 1
    if len(ids) > slots:
        raise ValueError(f"{len(ids)} objects in a cloud but only {slots} slots")
    target = np.zeros(len(labels), dtype=np.int64)
    if not len(ids):
        return target
    masks = labels[None, :] == ids[:, None]  # (J, N)
    cost = -(masks.astype(np.float64) @ log_probs[1:].T) / masks.sum(axis=1, keepdims=True)
    rows, cols = linear_sum_assignment(cost)  # cost (J, S): object j in slot s
    for row, col in zip(rows, cols, strict=True):
        target[masks[row]] = col + 1
    return target


def hungarian_loss(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Permutation-invariant segmentation loss (appendix C.1): Hungarian match, then CE.

    Args:
        logits: (B, 1 + S, N) float, the network's output.
        labels: (B, N) int, 0 = no object, i >= 1 = object i (ids arbitrary per cloud).

    Returns:
        () float, the mean per-point cross entropy against the matched targets.
    """
    log_probs = functional.log_softmax(logits, dim=1)
    held = log_probs.detach().cpu().double().numpy()
    numpy_labels = labels.cpu().numpy()
    targets = np.stack([match_slots(held[b], numpy_labels[b]) for b in range(len(held))])
    return functional.nll_loss(log_probs, torch.from_numpy(targets).to(logits.device))


def normalise_cloud(points: np.ndarray, table_z: float) -> np.ndarray:
    """Centred, scaled network input: (x - mean x, y - mean y, z - table_z) * INPUT_SCALE.

    Args:
        points: (M, 3) float, base frame [m], M >= 1.
        table_z: table height [m].

    Returns:
        (M, 3) float32 [-].
    """
    offset = np.array([*points[:, :2].mean(axis=0), table_z])
    return ((points - offset) * INPUT_SCALE).astype(np.float32)


def vote_labels(points: np.ndarray, labels: np.ndarray, neighbours: int) -> np.ndarray:
    """Neighbour-vote clean-up: each point takes the majority label of its nearest points.

    Args:
        points: (N, 3) float, any frame; labels: (N,) int64 >= 0; neighbours: k (capped at N),
            the point itself included.

    Returns:
        (N,) int64, the most frequent label among each point's k nearest (ties: lowest label).
    """
    k = min(neighbours, len(points))
    _, nearest = cKDTree(points).query(points, k=k)
    votes = labels[np.reshape(nearest, (len(points), k))]
    counts = np.zeros((len(points), int(labels.max()) + 1), dtype=np.int64)
    np.add.at(counts, (np.repeat(np.arange(len(points)), k), votes.reshape(-1)), 1)
    return np.asarray(counts.argmax(axis=1), dtype=np.int64)


def number_by_first_point(labels: np.ndarray) -> np.ndarray:
    """Relabel so objects are 1..K in the order of their first point (0 stays 0); (N,) uint32."""
    out = np.zeros(len(labels), dtype=np.uint32)
    ids, first = np.unique(labels[labels > 0], return_index=True)
    positions = np.flatnonzero(labels > 0)
    for rank, i in enumerate(np.argsort(first)):
        out[positions[labels[positions] == ids[i]]] = rank + 1
    return out


@dataclass(frozen=True)
class InferenceConfig:
    """How :class:`LearnedSegmenter` runs the network on one cloud."""

    num_points: int = 512  # subsample the network sees (the training scale)
    vote_neighbours: int = 10  # k of the neighbour vote (itself included)
    min_segment_points: int = 4  # smaller segments of the subsample become "no object"
    seed: int = 0  # of the subsample, drawn anew per cloud with this seed

    def __post_init__(self) -> None:
        if self.num_points < 1 or self.vote_neighbours < 1 or self.min_segment_points < 1:
            raise ValueError(f"num_points, vote_neighbours and min_segment_points must be >= 1, "
                             f"got {self.num_points}, {self.vote_neighbours}, "
                             f"{self.min_segment_points}")


@dataclass(frozen=True, eq=False)
class LearnedSegmenter:
    """:class:`~sqpd_core.perception.segmentation.Segmenter` by the DGCNN (module docstring).

    Attributes:
        net: the trained network (eval mode).
        table_z: table height [m] the heights are measured from.
        config: inference settings.
    """

    net: SegmentationNet
    table_z: float = CellGeometry.table_z
    config: InferenceConfig = InferenceConfig()

    def segment(self, points: np.ndarray) -> np.ndarray:
        """(M,) uint32 labels (0 = none, 1..K) of (M, 3) base-frame points [m], table removed."""
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or not np.isfinite(points).all():
            raise ValueError(f"points: expected finite (M, 3), got shape {points.shape}")
        if len(points) < 2:
            return np.zeros(len(points), dtype=np.uint32)
        rng = np.random.default_rng(self.config.seed)
        chosen = rng.choice(len(points), self.config.num_points,
                            replace=len(points) < self.config.num_points)
        sample = points[np.unique(chosen)]
        labels = predict_classes(self.net, normalise_cloud(sample, self.table_z))
        labels = vote_labels(sample, labels, self.config.vote_neighbours)
        sizes = np.bincount(labels, minlength=1)
        labels[sizes[labels] < self.config.min_segment_points] = 0
        nearest = cKDTree(sample).query(points)[1]
        return number_by_first_point(labels[nearest])


def predict_classes(net: SegmentationNet, normalised: np.ndarray) -> np.ndarray:
    """Arg-max class per point of one (N, 3) float32 normalised cloud; (N,) int64."""
    with torch.inference_mode():
        logits = net(torch.from_numpy(normalised).T[None])
    return logits[0].argmax(dim=0).numpy().astype(np.int64)


def segmentation_payload(net: SegmentationNet, provenance: Mapping[str, Any]
                         ) -> dict[str, Any]:
    """The checkpoint dict of a segmentation network (loadable with ``weights_only=True``)."""
    return {"format": SEGMENTATION_FORMAT, "version": SEGMENTATION_VERSION,
            "net_config": asdict(net.config), "input_scale": INPUT_SCALE,
            "state_dict": net.state_dict(), "provenance": dict(provenance)}


def set_threads(num_threads: int | None) -> None:
    """``torch.set_num_threads`` (process-wide) unless None; 0 = every usable CPU."""
    if num_threads is None:
        return
    if int(num_threads) < 0:
        raise ValueError(f"num_threads: expected >= 0 (0 = every usable CPU), got {num_threads}")
    torch.set_num_threads(int(num_threads) or usable_cpus())


def read_checkpoint(path: Path, fmt: str, version: int, what: str) -> dict[str, Any]:
    """The dict of a perception checkpoint (``torch.load``, weights only), checked.

    Args:
        path: the file; fmt, version: the format tag and version it must carry; what: the
            network's name for the messages ("segmentation", "recognition").

    Raises:
        ValueError: not such a checkpoint, another version, or another input scale.
    """
    data = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(data, dict) or data.get("format") != fmt:
        raise ValueError(f"{path}: not an sqpd {what} checkpoint")
    if data.get("version") != version:
        raise ValueError(f"{path}: {what} checkpoint version {data.get('version')} is not "
                         f"supported (expected {version})")
    if not math.isclose(float(data["input_scale"]), INPUT_SCALE):
        raise ValueError(f"{path}: trained with input scale {data['input_scale']}, this code "
                         f"uses {INPUT_SCALE}")
    return data


def load_segmentation_net(path: str | Path | None = None, *, num_threads: int | None = None
                          ) -> SegmentationNet:
    """The network of a checkpoint written by :func:`segmentation_payload`, in eval mode.

    Args:
        path: the checkpoint; None = the shipped ``assets/dgcnn_segmentation.pt``.
        num_threads: if given, torch threads for inference (process-wide); 0 = every usable CPU.

    Raises:
        ValueError: not a segmentation checkpoint, or an unsupported version or input scale.
    """
    data = read_checkpoint(ASSETS / SHIPPED_SEGMENTATION if path is None else Path(path),
                           SEGMENTATION_FORMAT, SEGMENTATION_VERSION, "segmentation")
    set_threads(num_threads)
    net = SegmentationNet(SegNetConfig.from_dict(data["net_config"]))
    net.load_state_dict(data["state_dict"])
    return net.eval()


def load_segmenter(path: str | Path | None = None, *, table_z: float = CellGeometry.table_z,
                   num_threads: int | None = None,
                   config: InferenceConfig = InferenceConfig()) -> LearnedSegmenter:
    """A :class:`LearnedSegmenter` with the network of ``path`` (None = the shipped weights)."""
    return LearnedSegmenter(load_segmentation_net(path, num_threads=num_threads), table_z, config)
