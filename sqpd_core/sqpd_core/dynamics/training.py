"""Training of the learned push dynamics models (SQPD-Net and the MLP baseline).

The loss is :func:`~sqpd_core.dynamics.loss.push_loss` (appendix C.2, eq. 11), the samples come
from :class:`~sqpd_core.dynamics.dataset.PushSampleDataset`, the training split is perturbed by
:func:`~sqpd_core.dynamics.augmentation.augment`.

Fixes over the authors' training loop: the validation loss is a fresh mean at every evaluation
(never a running average over evaluations), the noise augmentation is applied to the training
split only, and gradient clipping (if configured) runs after ``backward()``. Validation runs once
per epoch; ``best.pt`` is the epoch with the lowest validation loss and ``last.pt`` (weights +
optimiser + RNG state) is rewritten after every epoch, so an interrupted run resumes exactly where
it stopped.

Resuming is exact: the only random source of a run is one explicit ``torch.Generator`` (the
shuffling and the augmentation noise; the initialisation is seeded), saved in ``last.pt`` with the
weights, the normalisation, the optimiser state and the history, and the learning rate is a
function of the epoch. Every file is written with :func:`sqpd_core.provenance.atomic_output`, so a
run killed at any moment (``kill -9``) leaves the previous ``last.pt`` whole; re-running the same
command deletes the killed run's temporaries and redoes the unfinished epoch.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from sqpd_core.dynamics.dataset import PushSampleDataset
from sqpd_core.dynamics.loss import push_loss
from sqpd_core.dynamics.plots import plot_loss_curves
from sqpd_core.dynamics.sqpdnet import (
    CHECKPOINT_FORMAT,
    MODEL_CLASSES,
    Normalization,
    PushDynamicsNet,
    build_net,
    checkpoint_payload,
    predict_deltas,
    save_checkpoint,
)
from sqpd_core.dynamics.train_config import TrainConfig
from sqpd_core.provenance import remove_stale_temporaries, run_record, utc_now, write_json_atomic

__all__ = [
    "BEST_CHECKPOINT",
    "CURVE_FILE",
    "LAST_CHECKPOINT",
    "LOG_FILE",
    "TrainConfig",
    "train",
]

logger = logging.getLogger(__name__)

BEST_CHECKPOINT = "best.pt"
LAST_CHECKPOINT = "last.pt"
LOG_FILE = "train_log.json"
CURVE_FILE = "loss_curve.png"
# Fields that may change between a run and its resumption (they do not change the result).
_RESUMABLE_CHANGES = {"epochs", "device", "num_threads", "eval_batch_size"}
# What runs saved before a config field existed ran with.
_BEFORE_FIELD_EXISTED = {"lr_schedule": "constant", "weight_decay": 0.0, "init_checkpoint": ""}


@dataclass
class _RunState:
    """What changes while training: the network and everything a resumption must restore.

    ``history`` holds one dict per finished epoch (``epoch``, ``train_*``/``val_*`` losses,
    ``epoch_s``).
    """

    net: PushDynamicsNet
    normalization: Normalization
    optimizer: torch.optim.Optimizer
    generator: torch.Generator
    history: list[dict[str, Any]]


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
        command: the command line recorded as provenance (default: this process's).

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
    remove_stale_temporaries(out_dir)  # what a killed run was writing
    device = torch.device(config.device)
    frame = MODEL_CLASSES[config.model].frame
    train_set = PushSampleDataset.from_dir(train_dir, frame, progress=progress)
    val_set = PushSampleDataset.from_dir(val_dir, frame, progress=progress)
    provenance = run_record(data={"train": Path(train_dir), "val": Path(val_dir)},
                            seed=config.seed, command=command)
    provenance |= {"num_train_tuples": train_set.num_scenes,
                   "num_val_tuples": val_set.num_scenes, "train_config": asdict(config)}
    state = _initial_state(config, train_set, out_dir / LAST_CHECKPOINT if resume else None,
                           device)
    train_set, val_set = train_set.to(device), val_set.to(device)
    best_loss = min((h["val_loss"] for h in state.history), default=math.inf)

    epochs = tqdm(range(len(state.history), config.epochs), initial=len(state.history),
                  total=config.epochs, desc=f"train {config.model}", disable=not progress)
    for epoch in epochs:
        epoch_start = time.perf_counter()
        for group in state.optimizer.param_groups:
            group["lr"] = config.learning_rate(epoch)
        losses = _train_epoch(state, train_set, config, f"epoch {epoch + 1}", progress)
        val = _validation_loss(state.net, state.normalization, val_set, config)
        state.history.append({
            "epoch": epoch + 1,
            "train_loss": losses["loss"], "train_position": losses["position"],
            "train_orientation": losses["orientation"],
            "val_loss": val["loss"], "val_position": val["position"],
            "val_orientation": val["orientation"],
            "epoch_s": time.perf_counter() - epoch_start,
        })
        provenance["date"] = utc_now()
        best_loss = _save_epoch(state, config, provenance, out_dir, best_loss)
        epochs.set_postfix(train=f"{losses['loss']:.4g}", val=f"{val['loss']:.4g}")

    history = state.history
    log = {
        "provenance": provenance,  # includes the train config
        "history": history,
        "best": min(history, key=lambda h: h["val_loss"]) if history else None,
        "train_time_s": sum(h["epoch_s"] for h in history),
        "wall_time_s": time.perf_counter() - started,
        "num_train_samples": train_set.num_samples,
        "num_val_samples": val_set.num_samples,
    }
    write_json_atomic(out_dir / LOG_FILE, log)
    if history:
        plot_loss_curves(out_dir / CURVE_FILE, history,
                         f"{config.model} push dynamics: train on {Path(train_dir).name} "
                         f"({train_set.num_scenes} tuples), validate on {Path(val_dir).name} "
                         f"({val_set.num_scenes} tuples)",
                         orientation_weight=config.orientation_weight,
                         orientation_loss=config.orientation_loss)
    return log


def _initial_state(
    config: TrainConfig, train_set: PushSampleDataset, last_path: Path | None,
    device: torch.device,
) -> _RunState:
    """A seeded fresh network (normalised on ``train_set``), the weights and normalisation of
    ``config.init_checkpoint`` (fine-tuning), or the run saved in ``last_path`` if that file
    exists (its config must match ``config``); on ``device``."""
    with torch.random.fork_rng():  # seeded init without touching the caller's global RNG
        torch.manual_seed(config.seed)
        net = build_net(config.model).to(device)
    init = _load_init(config) if config.init_checkpoint else None
    if init is not None:
        net.load_state_dict(init["state_dict"])
    optimizer = torch.optim.AdamW(net.parameters(), lr=config.lr,  # fused: one kernel/step
                                  weight_decay=config.weight_decay, fused=True)
    generator = torch.Generator().manual_seed(config.seed)
    history: list[dict[str, Any]] = []
    if last_path is not None and last_path.exists():
        saved = torch.load(last_path, map_location="cpu", weights_only=True)
        _check_resumable(saved["training"]["config"], config, last_path)
        net.load_state_dict(saved["state_dict"])
        normalization = Normalization.from_dict(saved["normalization"])
        optimizer.load_state_dict(saved["training"]["optimizer"])
        generator.set_state(saved["training"]["rng"])
        history = list(saved["training"]["history"])
        logger.info("resuming %s after epoch %d", last_path, len(history))
    elif init is not None:  # the pretrained net's inputs stay scaled as it learned them
        normalization = Normalization.from_dict(init["normalization"])
    else:
        egos, target, _ = train_set.all_samples()
        normalization = Normalization.fit(egos, target[:, :2])
    return _RunState(net, normalization.to(device), optimizer, generator, history)


def _load_init(config: TrainConfig) -> dict[str, Any]:
    """The checkpoint ``config.init_checkpoint`` starts from; ValueError if it is not a
    checkpoint of ``config.model`` with the default network config."""
    path = Path(config.init_checkpoint)
    if not path.is_file():
        raise ValueError(f"init_checkpoint {path}: no such file")
    data = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"init_checkpoint {path}: not an sqpd dynamics checkpoint")
    if data.get("model") != config.model:
        raise ValueError(f"init_checkpoint {path}: holds a {data.get('model')!r} model, not "
                         f"{config.model!r}")
    if data.get("net_config") != build_net(config.model).config.to_dict():
        raise ValueError(f"init_checkpoint {path}: its network config {data.get('net_config')} "
                         "is not the one this run builds")
    return data


def _train_epoch(
    state: _RunState, train_set: PushSampleDataset, config: TrainConfig, desc: str,
    progress: bool,
) -> dict[str, float]:
    """One pass over the (shuffled, augmented) training split; its sample-weighted mean losses
    ``{"loss", "position" [m^2], "orientation"}``."""
    state.net.train()
    sums, count = np.zeros(3), 0
    batches = train_set.iter_batches(config.batch_size, generator=state.generator,
                                     noise_std=config.noise_std)
    for egos, target, order in tqdm(batches,
                                    total=math.ceil(train_set.num_scenes / config.batch_size),
                                    desc=desc, leave=False, disable=not progress):
        losses = push_loss(*predict_deltas(state.net, state.normalization, egos), target,
                           orientation_weight=config.orientation_weight,
                           orientation_loss=config.orientation_loss, yaw_order=order)
        state.optimizer.zero_grad(set_to_none=True)
        losses[0].backward()
        if config.grad_clip_norm is not None:
            torch.nn.utils.clip_grad_norm_(state.net.parameters(), config.grad_clip_norm)
        state.optimizer.step()
        sums += len(target) * np.array([float(x.detach()) for x in losses])
        count += len(target)
    loss, position, orientation = (float(x) for x in sums / count)
    return {"loss": loss, "position": position, "orientation": orientation}


def _validation_loss(
    net: PushDynamicsNet, normalization: Normalization, dataset: PushSampleDataset,
    config: TrainConfig,
) -> dict[str, float]:
    """Mean losses over a whole split, computed afresh (no state carried between calls)."""
    net.eval()
    sums, count = np.zeros(3), 0
    with torch.inference_mode():
        for egos, target, order in dataset.iter_batches(config.eval_batch_size):
            losses = push_loss(*predict_deltas(net, normalization, egos), target,
                               orientation_weight=config.orientation_weight,
                               orientation_loss=config.orientation_loss, yaw_order=order)
            sums += len(target) * np.array([float(x) for x in losses])
            count += len(target)
    loss, position, orientation = (float(x) for x in sums / count)
    return {"loss": loss, "position": position, "orientation": orientation}


def _save_epoch(
    state: _RunState, config: TrainConfig, provenance: dict[str, Any], out_dir: Path,
    best_loss: float,
) -> float:
    """Write ``last.pt`` (resumable) and, if the last epoch beat ``best_loss``, ``best.pt``;
    returns the new best validation loss."""
    payload = checkpoint_payload(state.net, state.normalization, provenance)
    metrics = state.history[-1]
    if metrics["val_loss"] < best_loss:
        best_loss = metrics["val_loss"]
        save_checkpoint(out_dir / BEST_CHECKPOINT, payload | {"metrics": metrics})
    save_checkpoint(out_dir / LAST_CHECKPOINT, payload | {"metrics": metrics, "training": {
        "config": asdict(config), "optimizer": state.optimizer.state_dict(),
        "rng": state.generator.get_state(), "history": state.history,
    }})
    return float(best_loss)


def _check_resumable(saved: dict[str, Any], config: TrainConfig, path: Path) -> None:
    """Raise ValueError if ``config`` differs from the run in ``path`` beyond resumable fields."""
    current = asdict(config)
    resumable = _RESUMABLE_CHANGES - ({"epochs"} if config.lr_schedule != "constant" else set())
    changed = sorted(k for k in current if k not in resumable
                     and saved.get(k, _BEFORE_FIELD_EXISTED.get(k)) != current[k])
    if changed:
        details = ", ".join(f"{k}: {saved.get(k)!r} -> {current[k]!r}" for k in changed)
        raise ValueError(f"{path}: cannot resume with a different config ({details}); "
                         "use another out_dir or resume=False")
