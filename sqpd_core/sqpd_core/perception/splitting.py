"""Splitting segments that hold two touching objects, and joining the pieces of one object, by
superquadric fit quality.

Locally convex clustering (:mod:`.segmentation`) separates touching objects where they meet at a
concave crease. Two objects of about the same height that touch side by side, or corner to
corner, meet without one, and come out as one segment. One upright superquadric explains such a
segment badly: on the sim cell's scenes the mean radial fit error of single objects stayed below
1.2 mm (99 segments) while merged pairs were above 2 mm. So a segment whose fit error exceeds
``max_fit_error`` is split in two:

1. ``inits`` seeded 2-means partitions of its xy points;
2. each partition refined ``refinements`` times by fitting one superquadric per part and giving
   every point to the surface it is radially closer to;
3. the partition with the lowest point-weighted fit error wins if both parts keep at least
   ``min_points`` points and ``min_fraction`` of the segment (a badly fitted, partly occluded
   box must not lose a corner), and its error is at most ``gain`` times the whole segment's.

Accepted parts are split again (up to ``max_depth``), so three touching objects can part too.

The other way round, an object partly hidden behind another can come as two pieces with the
occluder's shadow between them. Two segments closer than ``join_gap`` (xy) are joined when one
superquadric fits their union within ``max_fit_error``, or no worse than 1 / ``gain`` times
their own point-weighted error, the split's rule the other way round (:func:`join_pieces`, before
the split): a large object's fit error grows past ``max_fit_error`` (a 19 x 15 x 2.4 cm box of
the known set, well segmented, fits to 1.6-2.2 mm), and its pieces stayed apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.spatial import cKDTree

from sqpd_core.perception.fitting import FitConfig, FittedSuperquadric, fit_superquadric
from sqpd_core.superquadrics.functions import signed_radial_distance


@dataclass(frozen=True)
class SplitConfig:
    """When and how a segment is split (module docstring)."""

    max_fit_error: float = 0.0015  # segments fitted worse than this are tried [m]
    gain: float = 0.6  # a split must bring the error to at most this fraction [-]
    min_points: int = 30  # each part keeps at least this many points ...
    min_fraction: float = 0.2  # ... and at least this fraction of the segment's [-]
    inits: int = 3  # seeded 2-means starts
    refinements: int = 2  # fit-and-reassign rounds per start
    max_depth: int = 2  # splits of splits (3 touching objects need 2)
    join_gap: float = 0.02  # segments closer than this (xy) are tried as one object [m]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_fit_error) and self.max_fit_error > 0):
            raise ValueError(f"max_fit_error must be finite and > 0 [m], got "
                             f"{self.max_fit_error}")
        if not 0 <= self.min_fraction < 0.5:
            raise ValueError(f"min_fraction must lie in [0, 0.5), got {self.min_fraction}")
        if not 0 < self.gain < 1:
            raise ValueError(f"gain must lie in (0, 1), got {self.gain}")
        for name in ("min_points", "inits", "max_depth"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (math.isfinite(self.join_gap) and self.join_gap >= 0):
            raise ValueError(f"join_gap must be finite and >= 0 [m], got {self.join_gap}")
        if self.refinements < 0:
            raise ValueError(f"refinements must be >= 0, got {self.refinements}")


def _error(fits: list[FittedSuperquadric], counts: list[int]) -> float:
    """Point-weighted mean of the fits' errors [m]."""
    return sum(f.fit_error * c for f, c in zip(fits, counts, strict=True)) / sum(counts)


def _best_split(points: np.ndarray, whole: FittedSuperquadric, table_z: float,
                fit: FitConfig, config: SplitConfig, rng: np.random.Generator
                ) -> np.ndarray | None:
    """(K,) bool part mask of the best accepted split of one segment (K, 3) [m], or None."""
    best, best_error = None, config.gain * whole.fit_error
    for _ in range(config.inits):
        _, part = kmeans2(points[:, :2], 2, minit="++", seed=rng)
        for _ in range(config.refinements + 1):
            mask = part.astype(bool)
            if min(mask.sum(), (~mask).sum()) < max(config.min_points,
                                                    config.min_fraction * len(mask)):
                break
            fits = [fit_superquadric(points[m], table_z, fit, rng) for m in (~mask, mask)]
            error = _error(fits, [int((~mask).sum()), int(mask.sum())])
            if error < best_error:
                best, best_error = mask.copy(), error
            distance = np.abs(np.stack([signed_radial_distance(points, f.sizes, f.e1, f.e2,
                                                               f.pose) for f in fits]))
            part = np.argmin(distance, axis=0)
    return best


def _numbered(segments: list[np.ndarray], size: int) -> np.ndarray:
    """(size,) uint32 labels 1..K of point-index sets, numbered by their first point."""
    out = np.zeros(size, dtype=np.uint32)
    for number, index in enumerate(sorted(segments, key=lambda i: int(i[0])), start=1):
        out[index] = number
    return out


def _absorb_small(points: np.ndarray, labels: np.ndarray, config: SplitConfig) -> np.ndarray:
    """(M,) labels where segments under ``min_points`` points join the nearest other segment
    within ``join_gap`` (3-D), else become 0 (too small to be an object on their own)."""
    counts = np.bincount(labels, minlength=1)
    small = (counts < config.min_points) & (np.arange(len(counts)) > 0)
    if not small.any():
        return labels
    is_small = small[labels]
    large = (labels > 0) & ~is_small
    out = labels.copy()
    out[is_small] = 0
    if large.any():
        distance, nearest = cKDTree(points[large]).query(points[is_small])
        out[is_small] = np.where(distance <= config.join_gap, labels[large][nearest], 0)
    return out


def join_pieces(points: np.ndarray, labels: np.ndarray, table_z: float, fit: FitConfig,
                config: SplitConfig, rng: np.random.Generator) -> np.ndarray:
    """Labels with neighbouring segments joined where one superquadric fits their union.

    Segments under ``min_points`` points first join their nearest neighbour within
    ``join_gap`` or become 0. Pairs closer than ``join_gap`` in xy are tried nearest first and
    joined when the union's fit error is at most ``max_fit_error`` or at most the pair's
    point-weighted error / ``gain`` (a split of the union into the pair would be refused); a
    joined pair takes part in later tries as one segment. Arguments and result as for
    :func:`split_merged`.
    """
    points = np.asarray(points, dtype=np.float64)
    labels = _absorb_small(points, np.asarray(labels, dtype=np.uint32), config)
    segments = [np.flatnonzero(labels == k) for k in np.unique(labels[labels > 0])]
    trees = [cKDTree(points[s, :2]) for s in segments]
    pairs = []
    for i in range(len(segments)):
        for j in range(i + 1, len(segments)):
            gap = float(trees[i].query(points[segments[j], :2])[0].min())
            if gap <= config.join_gap:
                pairs.append((gap, i, j))
    owner = list(range(len(segments)))  # segment -> the segment it was joined into
    fits: dict[int, FittedSuperquadric] = {}
    for _, i, j in sorted(pairs):
        i, j = owner[i], owner[j]
        if i == j:
            continue
        for k in (i, j):
            if k not in fits:
                fits[k] = fit_superquadric(points[segments[k]], table_z, fit, rng)
        union = np.concatenate([segments[i], segments[j]])
        joined = fit_superquadric(points[union], table_z, fit, rng)
        parts = _error([fits[i], fits[j]], [len(segments[i]), len(segments[j])])
        if joined.fit_error <= max(config.max_fit_error, parts / config.gain):
            segments[i], fits[i] = union, joined
            owner = [i if o == j else o for o in owner]
    return _numbered([segments[k] for k in sorted(set(owner))], len(points))


def split_merged(points: np.ndarray, labels: np.ndarray, table_z: float, fit: FitConfig,
                 config: SplitConfig, rng: np.random.Generator) -> np.ndarray:
    """Labels with every badly fitted segment split into the parts that fit best.

    Args:
        points: (M, 3) float, base frame [m], table removed.
        labels: (M,) uint32, 0 = none, 1..K segments (e.g. :func:`.segmentation.segment_cloud`).
        table_z: table height [m].
        fit: superquadric fit settings.
        config: split settings.
        rng: draws the 2-means starts and the fits' subsamples.

    Returns:
        (M,) uint32, 0 = none, 1..K' segments numbered by their first point (K' >= K).
    """
    points = np.asarray(points, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.uint32)
    if labels.shape != (len(points),):
        raise ValueError(f"labels: expected ({len(points)},), got {labels.shape}")
    segments = [(np.flatnonzero(labels == k), 0) for k in np.unique(labels[labels > 0])]
    done: list[np.ndarray] = []
    while segments:
        index, depth = segments.pop()
        if depth >= config.max_depth or len(index) < 2 * config.min_points:
            done.append(index)
            continue
        whole = fit_superquadric(points[index], table_z, fit, rng)
        mask = (None if whole.fit_error <= config.max_fit_error
                else _best_split(points[index], whole, table_z, fit, config, rng))
        if mask is None:
            done.append(index)
        else:
            segments += [(index[~mask], depth + 1), (index[mask], depth + 1)]
    return _numbered(done, len(points))
