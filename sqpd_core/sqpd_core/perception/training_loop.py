"""The training loop shared by the learned perception networks (segmentation, recognition).

A step-based loop with a wall-time budget, because these networks are trained at reduced scale on
a CPU: Adam with a cosine learning rate over ``epochs`` passes of the training split (or over
``max_steps`` steps, if fewer), batches
from a seeded permutation per epoch (so a step's batch depends only on the seed and the step
number), and every ``checkpoint_every`` steps a validation, ``last.pt`` (weights, optimiser,
step, history: re-running the same command resumes there) and ``best.pt`` (the best validation
score so far, the payload the task ships). ``max_minutes`` stops an invocation after that much
wall time, at a step boundary, with a final validation and checkpoint.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from tqdm.auto import tqdm

from sqpd_core.provenance import utc_now, write_json_atomic

if TYPE_CHECKING:  # torch is imported where it runs: `sqpd --help` reads LoopConfig
    import torch

logger = logging.getLogger(__name__)

BEST_CHECKPOINT = "best.pt"
LAST_CHECKPOINT = "last.pt"
LOG_FILE = "train_log.json"
# Config fields that may change when a run is resumed (they do not change a step's result).
_RESUMABLE_CHANGES = {"epochs", "max_steps", "max_minutes", "threads", "checkpoint_every"}


@dataclass(frozen=True)
class LoopConfig:
    """Optimisation schedule and budget of one training run."""

    epochs: int = 2  # passes over the training split
    max_steps: int | None = None  # end the schedule after this many steps if fewer
    batch_size: int = 8  # samples per step
    lr: float = 1e-3  # Adam peak learning rate (cosine to 0 over all steps)
    seed: int = 1
    max_minutes: float = 35.0  # wall-time budget of one invocation [min]
    checkpoint_every: int = 250  # steps between validations / checkpoints
    threads: int | None = 1  # torch threads (None: torch's default)

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.checkpoint_every < 1:
            raise ValueError(f"epochs, batch_size and checkpoint_every must be >= 1, got "
                             f"{self.epochs}, {self.batch_size}, {self.checkpoint_every}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"lr must be finite and > 0, got {self.lr}")
        if not self.max_minutes > 0:
            raise ValueError(f"max_minutes must be > 0 [min], got {self.max_minutes}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")


class TrainingTask(Protocol):
    """What the loop trains: a network, its loss on a batch and its validation."""

    score_name: str  # the validation figure best.pt is chosen on
    higher_is_better: bool

    @property
    def net(self) -> torch.nn.Module:
        """The network being trained."""
        ...

    @property
    def num_train(self) -> int:
        """Training samples."""
        ...

    def counts(self) -> dict[str, int]:
        """Tuples and samples of both splits (``num_train_tuples``, ``num_val_tuples``,
        ``num_train_samples``, ``num_val_samples``), for the provenance."""
        ...

    def loss(self, indices: np.ndarray, rng: np.random.Generator) -> torch.Tensor:
        """Training loss of the samples ``indices`` (augmentation drawn from ``rng``)."""
        ...

    def validate(self) -> dict[str, float]:
        """Validation figures (``score_name`` among them), the net in eval mode."""
        ...

    def payload(self, provenance: Mapping[str, Any]) -> dict[str, Any]:
        """The checkpoint dict of the current network (what ``best.pt`` holds)."""
        ...


def train_task(task: TrainingTask, config: LoopConfig, out_dir: Path,
               provenance: dict[str, Any], resume: bool = True,
               progress: bool = True) -> dict[str, Any]:
    """Run (or resume) the loop; writes ``last.pt``, ``best.pt`` and ``train_log.json``.

    Args:
        task: the network and its data.
        config: schedule and budget.
        out_dir: run directory (created).
        provenance: the run record (command, data, seed, ...); stored in every checkpoint and
            the log, with the loop config added.
        resume: continue from ``out_dir/last.pt`` if present (same config but for epochs,
            max_steps, budget, threads and checkpoint interval; a changed schedule length
            changes the learning rate of the remaining steps).
        progress: a tqdm bar on stderr.

    Returns:
        The log: provenance, ``history`` (one entry per validation), ``best``, ``steps``,
        ``total_steps``, ``train_time_s`` (all invocations), ``wall_time_s`` (this one).
    """
    import torch

    started = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    previous_threads = torch.get_num_threads()
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    try:
        provenance = provenance | {"loop_config": asdict(config)}
        state = _load_or_start(task, config, out_dir / LAST_CHECKPOINT if resume else None)
        _run_steps(task, config, out_dir, provenance, state, started, progress)
    finally:
        torch.set_num_threads(previous_threads)
    history = state["history"]
    better: Callable[[dict[str, Any]], float] = (
        (lambda h: h[task.score_name]) if task.higher_is_better
        else (lambda h: -h[task.score_name]))
    log = {"provenance": provenance, "history": history,
           "best": max(history, key=better) if history else None,
           "steps": state["step"], "total_steps": _total_steps(task, config),
           "train_time_s": state["train_time_s"],
           "wall_time_s": time.perf_counter() - started}
    write_json_atomic(out_dir / LOG_FILE, log)
    return log


def _total_steps(task: TrainingTask, config: LoopConfig) -> int:
    total = config.epochs * max(task.num_train // config.batch_size, 1)
    return total if config.max_steps is None else min(total, config.max_steps)


def _load_or_start(task: TrainingTask, config: LoopConfig, last: Path | None
                   ) -> dict[str, Any]:
    """The optimiser and the loop state, fresh or restored from ``last`` (weights too)."""
    import torch

    optimizer = torch.optim.Adam(task.net.parameters(), lr=config.lr)
    state: dict[str, Any] = {"optimizer": optimizer, "step": 0, "history": [],
                             "train_time_s": 0.0, "best": None}
    if last is None or not last.exists():
        return state
    saved = torch.load(last, map_location="cpu", weights_only=True)
    mine, theirs = asdict(config), saved["loop_config"]
    changed = {k for k in mine if mine[k] != theirs.get(k)} - _RESUMABLE_CHANGES
    if changed:
        raise ValueError(f"{last}: saved with a different {sorted(changed)}; use another "
                         "--out or start afresh")
    task.net.load_state_dict(saved["state_dict"])
    optimizer.load_state_dict(saved["optimizer"])
    state |= {"step": int(saved["step"]), "history": list(saved["history"]),
              "train_time_s": float(saved["train_time_s"]), "best": saved["best"]}
    logger.info("resuming %s at step %d", last, state["step"])
    return state


def _batch(task: TrainingTask, config: LoopConfig, step: int) -> np.ndarray:
    """Sample indices of ``step``: its slice of the seeded permutation of its epoch."""
    per_epoch = max(task.num_train // config.batch_size, 1)
    epoch, position = divmod(step, per_epoch)
    order = np.random.default_rng([config.seed, epoch]).permutation(task.num_train)
    return order[position * config.batch_size:(position + 1) * config.batch_size]


def _run_steps(task: TrainingTask, config: LoopConfig, out_dir: Path,
               provenance: dict[str, Any], state: dict[str, Any], started: float,
               progress: bool) -> None:
    """Steps until the schedule ends or the budget is spent; validate + save periodically."""
    total = _total_steps(task, config)
    budget_s = config.max_minutes * 60.0
    bar = tqdm(total=total, initial=state["step"], desc="train", file=sys.stderr,
               mininterval=20.0, disable=not progress)
    running, saved_at = math.nan, state["step"]
    segment_start = time.perf_counter()
    while state["step"] < total and time.perf_counter() - started < budget_s:
        step = state["step"]
        for group in state["optimizer"].param_groups:
            group["lr"] = config.lr * 0.5 * (1.0 + math.cos(math.pi * step / total))
        task.net.train()
        loss = task.loss(_batch(task, config, step), np.random.default_rng([config.seed, 1,
                                                                             step]))
        state["optimizer"].zero_grad(set_to_none=True)
        loss.backward()
        state["optimizer"].step()
        value = float(loss.detach())
        running = value if math.isnan(running) else 0.98 * running + 0.02 * value
        state["step"] = step + 1
        bar.update(1)
        bar.set_postfix(loss=f"{running:.4g}", refresh=False)
        if state["step"] % config.checkpoint_every == 0 or state["step"] == total:
            state["train_time_s"] += time.perf_counter() - segment_start
            _checkpoint(task, config, out_dir, provenance, state, running)
            saved_at, segment_start = state["step"], time.perf_counter()
    bar.close()
    if state["step"] != saved_at:  # stopped by the budget between checkpoints
        state["train_time_s"] += time.perf_counter() - segment_start
        _checkpoint(task, config, out_dir, provenance, state, running)


def _checkpoint(task: TrainingTask, config: LoopConfig, out_dir: Path,
                provenance: dict[str, Any], state: dict[str, Any], running_loss: float) -> None:
    """Validate, append to the history, write last.pt and (if better) best.pt."""
    figures = task.validate()
    entry = {"step": state["step"], "train_loss": running_loss, **figures,
             "train_time_s": state["train_time_s"], "date": utc_now()}
    state["history"].append(entry)
    score = figures[task.score_name]
    best = state["best"]
    improved = best is None or (score > best if task.higher_is_better else score < best)
    record = provenance | {"date": utc_now(), "step": state["step"],
                           "train_time_s": state["train_time_s"], "validation": figures}
    if improved:
        state["best"] = score
        _save(out_dir / BEST_CHECKPOINT, task.payload(record))
    _save(out_dir / LAST_CHECKPOINT, {
        "state_dict": task.net.state_dict(), "optimizer": state["optimizer"].state_dict(),
        "step": state["step"], "history": state["history"], "best": state["best"],
        "train_time_s": state["train_time_s"], "loop_config": asdict(config)})
    print(f"step {state['step']}: loss {running_loss:.4g}, "
          + ", ".join(f"{k} {v:.4g}" for k, v in figures.items())
          + (" (best)" if improved else ""), file=sys.stderr, flush=True)


def _save(path: Path, payload: Mapping[str, Any]) -> None:
    """torch.save atomically (temp file + rename)."""
    import torch

    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(dict(payload), tmp)
    tmp.replace(path)
