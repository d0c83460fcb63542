"""Training and evaluation of the learned push dynamics models (SQPD-Net and the MLP baseline).

Loss (appendix C.2, eq. 11), per ego sample, averaged over the batch::

    |dxy_gt - dxy_pred|^2  [m^2]  +  w * d(dtheta_gt, dtheta_pred),   w = 0.1

with ``d = 1 - cos(dtheta_gt - dtheta_pred)`` (``orientation_loss='cosine'``, the paper and the
default) or ``(1 - cos)^2`` (``'squared_cosine'``, what the reference code trains; its gradient
vanishes like ``dtheta^3`` near the optimum, which is why it is not the default). The cosine is
computed as ``1 - <(cos, sin)_gt, (cos, sin)_pred>``, without an ``atan2``.

Fixes over the authors' training loop: the validation loss is a fresh mean at every evaluation
(never a running average over evaluations), the noise augmentation is applied to the training
split only, and gradient clipping (if configured) runs after ``backward()``. Validation runs once
per epoch; ``best.pt`` is the epoch with the lowest validation loss and ``last.pt`` (weights +
optimiser + RNG state) is rewritten after every epoch, so an interrupted run resumes exactly where
it stopped.

Metrics (docs/ARCHITECTURE.md, "Metrics"): per object, moved or not, position error ``|dxy_pred -
dxy_gt|`` [cm] of the superquadric origin in the base frame and orientation error
``|wrap(dtheta_pred - dtheta_gt)|`` [deg] of the planar yaw (the yaw of ``C`` in ``T = C U``),
mean and std, overall and by object count.
"""

from __future__ import annotations

import json
import logging
import math
import shlex
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from tqdm.auto import tqdm

from sqpd_core.data.dataset import PushTuple, load_tuple, tuple_paths
from sqpd_core.dynamics.features import (
    EXPONENTS,
    POSE,
    SHAPE,
    EgoBatch,
    FeatureFrame,
    SceneFeatures,
    encode_scene,
    motion_labels,
)
from sqpd_core.dynamics.interface import DynamicsModel, ObjectSet, PushBatch
from sqpd_core.dynamics.sqpdnet import (
    MODEL_CLASSES,
    Normalization,
    build_net,
    checkpoint_payload,
    predict_deltas,
    save_checkpoint,
)
from sqpd_core.geometry import planar_frame, wrap_angle, yaw_of
from sqpd_core.superquadrics import EXPONENT_MAX, EXPONENT_MIN

__all__ = [
    "BEST_CHECKPOINT",
    "LAST_CHECKPOINT",
    "PushSampleDataset",
    "TrainConfig",
    "augment",
    "evaluate_model",
    "push_loss",
    "train",
]

logger = logging.getLogger(__name__)

BEST_CHECKPOINT = "best.pt"
LAST_CHECKPOINT = "last.pt"
LOG_FILE = "train_log.json"
CURVE_FILE = "loss_curve.png"
ORIENTATION_LOSSES = ("cosine", "squared_cosine")
# Fields that may change between a run and its resumption (they do not change the result).
_RESUMABLE_CHANGES = {"epochs", "device", "num_threads", "eval_batch_size"}


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one training run (defaults: appendix C.2 / reference config).

    Attributes:
        model: 'sqpdnet' (SE(2)-equivariant, object-frame inputs) or 'mlp' (world frame).
        epochs: total passes over the training split, counting epochs done before a resume.
        batch_size: scenes (push tuples) per optimiser step; each gives 1-4 ego samples.
        lr: Adam learning rate (no weight decay, no schedule).
        orientation_weight: w of the loss (position term in m^2, orientation term unitless).
        orientation_loss: 'cosine' = 1 - cos(dtheta error) (appendix eq. 11) or
            'squared_cosine' = (1 - cos)^2 (the reference code).
        noise_std: sigma of the multiplicative N(1, sigma) noise on the non-ego poses and on
            every shape parameter (training split only); 0 disables it.
        grad_clip_norm: max global L2 norm of the gradient, clipped after backward; None = off.
        seed: seeds the initialisation, the shuffling and the noise.
        device: torch device for training ('cpu'; 'cuda' where available).
        num_threads: torch intra-op threads while training (restored afterwards); None keeps
            the current setting. 1 is as fast for the small batches and robust on a loaded CPU.
        eval_batch_size: scenes per validation forward pass (speed only).
    """

    model: str = "sqpdnet"
    epochs: int = 500
    batch_size: int = 8
    lr: float = 5e-4
    orientation_weight: float = 0.1
    orientation_loss: str = "cosine"
    noise_std: float = 0.02
    grad_clip_norm: float | None = None
    seed: int = 1
    device: str = "cpu"
    num_threads: int | None = None
    eval_batch_size: int = 256

    def __post_init__(self) -> None:
        if self.model not in MODEL_CLASSES:
            raise ValueError(f"model: expected one of {sorted(MODEL_CLASSES)}, got {self.model!r}")
        if self.orientation_loss not in ORIENTATION_LOSSES:
            raise ValueError(f"orientation_loss: expected one of {ORIENTATION_LOSSES}, "
                             f"got {self.orientation_loss!r}")
        for name in ("epochs", "batch_size", "eval_batch_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {getattr(self, name)}")
        if not (math.isfinite(self.lr) and self.lr > 0.0):
            raise ValueError(f"lr: expected a finite value > 0, got {self.lr}")
        if not (math.isfinite(self.orientation_weight) and self.orientation_weight >= 0.0):
            raise ValueError(f"orientation_weight: expected >= 0, got {self.orientation_weight}")
        if not (0.0 <= self.noise_std < 0.5):
            raise ValueError(f"noise_std: expected in [0, 0.5), got {self.noise_std}")
        if self.grad_clip_norm is not None and not self.grad_clip_norm > 0.0:
            raise ValueError(f"grad_clip_norm: expected > 0 or None, got {self.grad_clip_norm}")
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"num_threads: expected >= 1 or None, got {self.num_threads}")
        try:
            torch.device(self.device)
        except RuntimeError as err:
            raise ValueError(f"device: {err}") from None

    @property
    def frame(self) -> FeatureFrame:
        """The feature frame of :attr:`model`."""
        return MODEL_CLASSES[self.model].frame


def augment(features: SceneFeatures, noise_std: float, generator: torch.Generator) -> SceneFeatures:
    """Multiplicative N(1, noise_std) noise (as the authors' training), drawn per ego sample.

    Perturbs the pose entries (position, rotation) of every non-ego column and the shape entries
    (half-extents, exponents) of every column, the ego's own included (so the ego encoding,
    which is the diagonal column, gets the same shape noise); exponents are clipped back to
    [EXPONENT_MIN, EXPONENT_MAX]. Padding stays zero.

    Args:
        features: K scenes (un-augmented).
        noise_std: sigma of the factor.
        generator: the only source of randomness.

    Returns:
        The perturbed scenes (new tensors; ``features`` is unchanged).
    """
    objects = features.objects
    noise = 1.0 + noise_std * torch.randn(objects.shape, generator=generator,
                                          dtype=objects.dtype).to(objects.device)
    others = ~torch.eye(objects.shape[1], dtype=torch.bool, device=objects.device)
    factor = torch.ones_like(objects)
    factor[:, others, POSE] = noise[:, others, POSE]
    factor[..., SHAPE] = noise[..., SHAPE]
    noisy = objects * factor
    pair = features.mask[:, :, None] & features.mask[:, None, :]
    noisy[..., EXPONENTS] = torch.where(
        pair[..., None], noisy[..., EXPONENTS].clamp(EXPONENT_MIN, EXPONENT_MAX), 0.0)
    return SceneFeatures(noisy, features.action, features.mask)


class PushSampleDataset:
    """The push tuples of one split, encoded once (one sample per ego object).

    Attributes:
        features: (S, N) scenes padded to the largest object count N of the split.
        targets: (S, N, 3) float32 labels ``(dx (m), dy (m), dtheta (rad))`` in the model's
            frame (aligned body frame of the pose before the push for SQPD-Net, base frame for
            the baseline); zero for padding.
    """

    def __init__(self, features: SceneFeatures, targets: torch.Tensor) -> None:
        self.features = features
        self.targets = targets

    @classmethod
    def from_tuples(cls, tuples: Sequence[PushTuple], frame: FeatureFrame) -> PushSampleDataset:
        """Encode ``tuples`` (ground-truth shape classes) for a model reading ``frame``."""
        if not tuples:
            raise ValueError("no push tuples to encode")
        s, n = len(tuples), max(t.num_objects for t in tuples)
        poses_before = np.tile(np.eye(4), (s, n, 1, 1))
        poses_after = poses_before.copy()
        sizes, exponents = np.ones((s, n, 3)), np.full((s, n, 2), EXPONENT_MIN)
        shape_class, mask = np.zeros((s, n), np.uint8), np.zeros((s, n), bool)
        for row, t in enumerate(tuples):
            m = t.num_objects
            poses_before[row, :m], poses_after[row, :m] = t.poses_before, t.poses_after
            sizes[row, :m] = t.sizes
            exponents[row, :m] = np.stack([t.e1, t.e2], axis=-1)
            shape_class[row, :m], mask[row, :m] = t.shape_class, True
        features, aligned = encode_scene(
            poses_before, sizes, exponents, shape_class,
            np.stack([t.push_start for t in tuples]), np.array([t.push_yaw for t in tuples]),
            np.array([t.table_z for t in tuples]), frame=frame, mask=mask,
        )
        labels = motion_labels(aligned.poses, aligned.apply(poses_after), frame)
        labels = np.where(mask[..., None], labels, 0.0)
        return cls(features, torch.from_numpy(labels.astype(np.float32)))

    @classmethod
    def from_dir(
        cls, directory: Path, frame: FeatureFrame, *, progress: bool = False
    ) -> PushSampleDataset:
        """Load and encode every tuple of a split directory (see :mod:`sqpd_core.data.dataset`)."""
        paths = tuple_paths(Path(directory))
        if not paths:
            raise ValueError(f"{directory}: no push tuples found")
        tuples = [load_tuple(p) for p in tqdm(paths, desc=f"load {Path(directory).name}",
                                              disable=not progress, leave=False)]
        return cls.from_tuples(tuples, frame)

    @property
    def num_scenes(self) -> int:
        return int(self.features.mask.shape[0])

    @property
    def num_samples(self) -> int:
        return int(self.features.mask.sum())

    def to(self, device: torch.device | str) -> PushSampleDataset:
        """The same samples on ``device``."""
        f = self.features
        return PushSampleDataset(
            SceneFeatures(f.objects.to(device), f.action.to(device), f.mask.to(device)),
            self.targets.to(device))

    def all_samples(self) -> tuple[EgoBatch, torch.Tensor]:
        """Every ego sample (un-augmented) and its (B, 3) label."""
        return self.features.egos(), self.targets[self.features.mask]

    def iter_batches(
        self,
        batch_size: int,
        *,
        generator: torch.Generator | None = None,
        noise_std: float = 0.0,
    ) -> Iterator[tuple[EgoBatch, torch.Tensor]]:
        """Batches of ``batch_size`` scenes, flattened to their real egos.

        Args:
            batch_size: scenes per batch (the last batch may be smaller).
            generator: if given, the scene order is shuffled with it (and the noise drawn
                from it); if None, scenes come in order.
            noise_std: sigma of :func:`augment` (needs ``generator``); 0 = no augmentation.

        Yields:
            (ego batch, (B, 3) float32 labels).
        """
        if noise_std > 0.0 and generator is None:
            raise ValueError("augmentation needs a generator")
        order = (torch.randperm(self.num_scenes, generator=generator) if generator is not None
                 else torch.arange(self.num_scenes))
        device = self.features.mask.device
        for start in range(0, self.num_scenes, batch_size):
            index = order[start:start + batch_size].to(device)
            features = self.features.select(index)
            if noise_std > 0.0:
                features = augment(features, noise_std, generator)
            yield features.egos(), self.targets[index][features.mask]


def push_loss(
    position: torch.Tensor,
    direction: torch.Tensor,
    target: torch.Tensor,
    *,
    orientation_weight: float,
    orientation_loss: str = "cosine",
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Loss of B ego predictions (see the module docstring).

    Args:
        position: (B, 2) float32 predicted ``(dx, dy)`` (m).
        direction: (B, 2) float32 predicted unit ``(cos, sin)`` of ``dtheta``.
        target: (B, 3) float32 labels ``(dx (m), dy (m), dtheta (rad))``.
        orientation_weight: w.
        orientation_loss: 'cosine' or 'squared_cosine'.

    Returns:
        Scalars: total loss, mean squared position error (m^2), mean orientation term.
    """
    position_error = (position - target[:, :2]).square().sum(dim=-1)
    cosine_error = 1.0 - (direction[:, 0] * torch.cos(target[:, 2])
                          + direction[:, 1] * torch.sin(target[:, 2]))
    orientation_error = cosine_error if orientation_loss == "cosine" else cosine_error.square()
    total = position_error + orientation_weight * orientation_error
    return total.mean(), position_error.mean(), orientation_error.mean()


def _validation_loss(
    net: torch.nn.Module, normalization: Normalization, dataset: PushSampleDataset,
    config: TrainConfig,
) -> dict[str, float]:
    """Mean losses over a whole split, computed afresh (no state carried between calls)."""
    net.eval()
    sums, count = np.zeros(3), 0
    with torch.inference_mode():
        for egos, target in dataset.iter_batches(config.eval_batch_size):
            losses = push_loss(*predict_deltas(net, normalization, egos), target,
                               orientation_weight=config.orientation_weight,
                               orientation_loss=config.orientation_loss)
            sums += len(target) * np.array([float(x) for x in losses])
            count += len(target)
    loss, position, orientation = (float(x) for x in sums / count)
    return {"loss": loss, "position": position, "orientation": orientation}


def _git_commit(start: Path) -> str | None:
    """Commit of the git checkout containing ``start``, read from ``.git`` (None if unknown)."""
    for directory in (start, *start.parents):
        git = directory / ".git"
        if git.is_file():  # a worktree or submodule: "gitdir: <path>"
            text = git.read_text().strip()
            git = (directory / text.removeprefix("gitdir:").strip()).resolve()
        if not git.is_dir():
            continue
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head
        ref = head.removeprefix("ref:").strip()
        common = git / (git / "commondir").read_text().strip() if (git / "commondir").is_file() \
            else git
        for root in (git, common):
            if (root / ref).is_file():
                return (root / ref).read_text().strip()
        packed = common / "packed-refs"
        if packed.is_file():
            for line in packed.read_text().splitlines():
                if line.endswith(f" {ref}"):
                    return line.split()[0]
        return None
    return None


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(path)


def _plot_losses(path: Path, history: list[dict[str, Any]], title: str) -> None:
    """Train/validation loss per epoch (log scale), written with the Agg canvas (no pyplot)."""
    figure = Figure(figsize=(6.0, 4.0), dpi=100)
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    epochs = [h["epoch"] for h in history]
    ax.plot(epochs, [h["train_loss"] for h in history], label="train")
    ax.plot(epochs, [h["val_loss"] for h in history], label="validation")
    ax.set(xlabel="epoch", ylabel="loss", yscale="log", title=title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    figure.tight_layout()
    figure.savefig(path)


def train(
    config: TrainConfig,
    train_dir: Path,
    val_dir: Path,
    out_dir: Path,
    resume: bool = True,
    progress: bool = True,
    command: str | None = None,
) -> dict[str, Any]:
    """Train a dynamics model on a split directory, selecting on a validation split.

    Writes into ``out_dir``: ``best.pt`` (lowest validation loss), ``last.pt`` (every epoch, with
    the optimiser and RNG state for resuming), ``train_log.json`` (provenance with the config,
    per-epoch losses and times) and ``loss_curve.png``.

    Args:
        config: the hyper-parameters.
        train_dir, val_dir: split directories of push tuples.
        out_dir: run directory (created).
        resume: continue from ``out_dir/last.pt`` if it exists (the config must match, except
            for epochs, device, threads and eval batch size); False starts afresh.
        progress: show tqdm progress bars.
        command: the command line recorded as provenance (default: ``sys.argv``).

    Returns:
        The training log (as written to ``train_log.json``).
    """
    if config.num_threads is None:
        return _train(config, train_dir, val_dir, out_dir, resume, progress, command)
    previous = torch.get_num_threads()
    torch.set_num_threads(config.num_threads)
    try:
        return _train(config, train_dir, val_dir, out_dir, resume, progress, command)
    finally:
        torch.set_num_threads(previous)


def _train(
    config: TrainConfig, train_dir: Path, val_dir: Path, out_dir: Path, resume: bool,
    progress: bool, command: str | None,
) -> dict[str, Any]:
    """:func:`train` with the thread count already set."""
    started = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    device = torch.device(config.device)
    train_set = PushSampleDataset.from_dir(train_dir, config.frame, progress=progress)
    val_set = PushSampleDataset.from_dir(val_dir, config.frame, progress=progress)
    provenance = {
        "command": command if command is not None else shlex.join(sys.argv),
        "seed": config.seed,
        "train_dir": str(Path(train_dir).resolve()),
        "val_dir": str(Path(val_dir).resolve()),
        "num_train_tuples": train_set.num_scenes,
        "num_val_tuples": val_set.num_scenes,
        "git_commit": _git_commit(Path(__file__).resolve().parent),
        "train_config": asdict(config),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
    }

    with torch.random.fork_rng():  # seeded init without touching the caller's global RNG
        torch.manual_seed(config.seed)
        net = build_net(config.model).to(device)
    optimizer = torch.optim.Adam(net.parameters(), lr=config.lr, fused=True)  # one kernel/step
    generator = torch.Generator().manual_seed(config.seed)
    history: list[dict[str, Any]] = []
    last_path, best_path = out_dir / LAST_CHECKPOINT, out_dir / BEST_CHECKPOINT
    if resume and last_path.exists():
        state = torch.load(last_path, map_location="cpu", weights_only=True)
        _check_resumable(state["training"]["config"], config, last_path)
        net.load_state_dict(state["state_dict"])
        normalization = Normalization.from_dict(state["normalization"])
        optimizer.load_state_dict(state["training"]["optimizer"])
        generator.set_state(state["training"]["rng"])
        history = list(state["training"]["history"])
        logger.info("resuming %s after epoch %d", last_path, len(history))
    else:
        egos, target = train_set.all_samples()
        normalization = Normalization.fit(egos, target[:, :2])
    normalization = normalization.to(device)
    train_set, val_set = train_set.to(device), val_set.to(device)
    best_loss = min((h["val_loss"] for h in history), default=math.inf)

    epochs = tqdm(range(len(history), config.epochs), initial=len(history), total=config.epochs,
                  desc=f"train {config.model}", disable=not progress)
    for epoch in epochs:
        epoch_start = time.perf_counter()
        net.train()
        sums, count = np.zeros(3), 0
        batches = train_set.iter_batches(config.batch_size, generator=generator,
                                         noise_std=config.noise_std)
        for egos, target in tqdm(batches, total=math.ceil(train_set.num_scenes / config.batch_size),
                                 desc=f"epoch {epoch + 1}", leave=False, disable=not progress):
            losses = push_loss(*predict_deltas(net, normalization, egos), target,
                               orientation_weight=config.orientation_weight,
                               orientation_loss=config.orientation_loss)
            optimizer.zero_grad(set_to_none=True)
            losses[0].backward()
            if config.grad_clip_norm is not None:
                torch.nn.utils.clip_grad_norm_(net.parameters(), config.grad_clip_norm)
            optimizer.step()
            sums += len(target) * np.array([float(x.detach()) for x in losses])
            count += len(target)
        val = _validation_loss(net, normalization, val_set, config)
        train_loss, train_position, train_orientation = (float(x) for x in sums / count)
        history.append({
            "epoch": epoch + 1,
            "train_loss": train_loss, "train_position": train_position,
            "train_orientation": train_orientation,
            "val_loss": val["loss"], "val_position": val["position"],
            "val_orientation": val["orientation"],
            "epoch_s": time.perf_counter() - epoch_start,
        })
        provenance["date"] = datetime.now(UTC).isoformat(timespec="seconds")
        payload = checkpoint_payload(net, normalization, provenance)
        if val["loss"] < best_loss:
            best_loss = val["loss"]
            save_checkpoint(best_path, payload | {"metrics": history[-1]})
        save_checkpoint(last_path, payload | {"metrics": history[-1], "training": {
            "config": asdict(config), "optimizer": optimizer.state_dict(),
            "rng": generator.get_state(), "history": history,
        }})
        epochs.set_postfix(train=f"{train_loss:.4g}", val=f"{val['loss']:.4g}")

    log = {
        "provenance": provenance,  # includes the train config
        "history": history,
        "best": min(history, key=lambda h: h["val_loss"]) if history else None,
        "train_time_s": sum(h["epoch_s"] for h in history),
        "wall_time_s": time.perf_counter() - started,
        "num_train_samples": train_set.num_samples,
        "num_val_samples": val_set.num_samples,
    }
    _write_json(out_dir / LOG_FILE, log)
    if history:
        _plot_losses(out_dir / CURVE_FILE, history, f"{config.model} push dynamics")
    return log


def _check_resumable(saved: dict[str, Any], config: TrainConfig, path: Path) -> None:
    """Raise ValueError if ``config`` differs from the run in ``path`` beyond resumable fields."""
    current = asdict(config)
    changed = sorted(k for k in current if k not in _RESUMABLE_CHANGES
                     and saved.get(k) != current[k])
    if changed:
        details = ", ".join(f"{k}: {saved.get(k)!r} -> {current[k]!r}" for k in changed)
        raise ValueError(f"{path}: cannot resume with a different config ({details}); "
                         "use another out_dir or resume=False")


def _planar_yaw(poses: np.ndarray) -> np.ndarray:
    """(..., 4, 4) poses -> (...) yaw (rad) of their planar frames C."""
    return yaw_of(planar_frame(poses)[..., :3, :3])


def _summary(position_cm: np.ndarray, orientation_deg: np.ndarray) -> dict[str, Any]:
    return {
        "count": int(position_cm.size),
        "position_cm": {"mean": float(np.mean(position_cm)), "std": float(np.std(position_cm))},
        "orientation_deg": {"mean": float(np.mean(orientation_deg)),
                            "std": float(np.std(orientation_deg))},
    }


def evaluate_model(
    model: DynamicsModel, tuples: Iterable[PushTuple], *, progress: bool = False
) -> dict[str, Any]:
    """Dynamics errors of any backend on push tuples (docs/ARCHITECTURE.md, Metrics).

    Every object counts, moved or not. Position error = ``|dxy_pred - dxy_gt|`` (cm) of the
    object origin in the base frame; orientation error = ``|wrap(dtheta_pred - dtheta_gt)|``
    (deg) of the planar yaw. A model with a ``table_z`` attribute must match each tuple's table.

    Args:
        model: the backend (one ``predict`` call per tuple, K = 1).
        tuples: the test tuples.
        progress: show a tqdm bar.

    Returns:
        ``{"num_tuples", "overall": summary, "by_num_objects": {"1": summary, ...}}`` where a
        summary is ``{"count", "position_cm": {"mean", "std"}, "orientation_deg": {...}}``.
    """
    position: dict[int, list[np.ndarray]] = {}
    orientation: dict[int, list[np.ndarray]] = {}
    for t in tqdm(tuples, desc=f"evaluate {model.name}", disable=not progress, leave=False):
        before, after = t.poses_before, t.poses_after
        objects = ObjectSet.before_push(t)
        push = PushBatch(t.push_start[None].astype(np.float64), np.array([float(t.push_yaw)]))
        predicted = model.predict(before[None], objects, push)[0]
        dxy_gt = after[:, :2, 3] - before[:, :2, 3]
        dxy_pred = predicted[:, :2, 3] - before[:, :2, 3]
        yaw_before = _planar_yaw(before)
        dtheta_gt = wrap_angle(_planar_yaw(after) - yaw_before)
        dtheta_pred = wrap_angle(_planar_yaw(predicted) - yaw_before)
        n = t.num_objects
        position.setdefault(n, []).append(100.0 * np.linalg.norm(dxy_pred - dxy_gt, axis=-1))
        orientation.setdefault(n, []).append(
            np.degrees(np.abs(wrap_angle(dtheta_pred - dtheta_gt))))
    if not position:
        raise ValueError("no tuples to evaluate")
    counts = sorted(position)
    return {
        "model": model.name,
        "num_tuples": sum(len(position[n]) for n in counts),
        "overall": _summary(np.concatenate([np.concatenate(position[n]) for n in counts]),
                            np.concatenate([np.concatenate(orientation[n]) for n in counts])),
        "by_num_objects": {str(n): _summary(np.concatenate(position[n]),
                                            np.concatenate(orientation[n])) for n in counts},
    }

