"""The adaptation study: fine-tuning the shipped model on recorded pushes of another cell.

``sqpd eval finetune`` (appendix E.3's R-SQPD-Net, on our stand-in for a real cell): the tuples
``sqpd dataset from-bag`` labelled from a recording of the other cell are split in recording
order into a training pool and a validation split (the last ``val_fraction``; model selection
uses these labels only, never ground truth). For each training size n (the first n pool
tuples) two runs of :func:`sqpd_core.dynamics.training.train`:

- ``finetuned``: from the shipped checkpoint (``init_checkpoint``), ``finetune_epochs`` at the
  lower rate ``finetune_lr``;
- ``scratch``: a fresh network on the same n tuples, the default recipe's rate, ``scratch_epochs``.

Every best checkpoint, the unadapted shipped model (``base``) and the PyBullet baseline (it
simulates the training cell) are then scored on the held-out tuples of the other cell, which
``sqpd generate --domain shifted`` wrote with ground truth: position error [cm] and
symmetry-aware orientation error [deg] over every object (:mod:`sqpd_core.dynamics.evaluation`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from sqpd_core.data.dataset import load_tuple, tuple_paths
from sqpd_core.dynamics.checkpoints import shipped_checkpoint
from sqpd_core.dynamics.evaluation import evaluate_models
from sqpd_core.dynamics.registry import create_backend
from sqpd_core.dynamics.train_config import TrainConfig
from sqpd_core.dynamics.training import BEST_CHECKPOINT, train

#: The figures of every model in the study's JSON.
FIGURES = ("pos_err_cm", "rot_sym_err_deg")


@dataclass(frozen=True)
class FinetuneConfig:
    """Settings of the study (validated, ``ValueError``)."""

    pushes: tuple[int, ...] = (50, 100, 200)  # training sizes [tuples], increasing
    val_fraction: float = 0.2  # last part of the recorded tuples kept for validation
    finetune_epochs: int = 40
    finetune_lr: float = 1e-4  # peak rate of the cosine schedule when fine-tuning
    scratch_epochs: int = 80
    seed: int = 1
    num_threads: int | None = 1  # torch threads of training and evaluation
    baselines: tuple[str, ...] = ("pybullet", "static")  # scored beside the learned models

    def __post_init__(self) -> None:
        if not self.pushes or list(self.pushes) != sorted(set(self.pushes)) \
                or self.pushes[0] < 1:
            raise ValueError(f"pushes: expected increasing sizes >= 1, got {self.pushes}")
        if not 0.0 < self.val_fraction < 0.5:
            raise ValueError(f"val_fraction: expected in (0, 0.5), got {self.val_fraction}")
        if self.finetune_epochs < 1 or self.scratch_epochs < 1:
            raise ValueError("finetune_epochs and scratch_epochs must be >= 1")
        if not (math.isfinite(self.finetune_lr) and self.finetune_lr > 0):
            raise ValueError(f"finetune_lr: expected > 0, got {self.finetune_lr}")


def _link_split(paths: Sequence[Path], directory: Path) -> Path:
    """``directory`` holding symbolic links to ``paths`` (a split without copying)."""
    directory.mkdir(parents=True, exist_ok=True)
    for old in directory.glob("*.npz"):
        old.unlink()
    for path in paths:
        os.symlink(path.resolve(), directory / path.name)
    return directory


def _figures(entry: Mapping[str, Any]) -> dict[str, float]:
    return {name: entry[name] for name in FIGURES}


def run_study(recorded: Path, test: Path, out: Path, config: FinetuneConfig,
              progress: bool = True) -> dict[str, Any]:
    """Run the study (module docstring) in ``out``; its figures.

    Returns:
        ``{"pushes": [n, ...], "recorded_pushes": [executed pushes of the recording the
        first n tuples came from, ...], "base": {pos_err_cm, rot_sym_err_deg}, "<baseline>": {...},
        "finetuned": {"pos_err_cm": [...], "rot_sym_err_deg": [...], "checkpoints": [...]},
        "scratch": {same}, "num_test_tuples", "num_val_tuples", "config"}``, lists in the order
        of ``pushes``.

    Raises:
        ValueError: fewer recorded tuples than the largest training size needs.
    """
    paths = tuple_paths(recorded)
    num_val = max(1, round(config.val_fraction * len(paths)))
    pool, val = paths[:-num_val], paths[-num_val:]
    if config.pushes[-1] > len(pool):
        raise ValueError(f"{recorded}: {len(paths)} tuples leave {len(pool)} for training "
                         f"after {num_val} for validation, fewer than {config.pushes[-1]}")
    test_tuples = [load_tuple(p) for p in tuple_paths(test)]
    if not test_tuples:
        raise ValueError(f"{test}: no tuples")
    out = Path(out)
    val_dir = _link_split(val, out / "splits" / "val")
    shipped = shipped_checkpoint("sqpdnet")
    base_train = TrainConfig(seed=config.seed, num_threads=config.num_threads)
    runs: dict[str, list[Path]] = {"finetuned": [], "scratch": []}
    for n in config.pushes:
        train_dir = _link_split(pool[:n], out / "splits" / f"train_{n}")
        recipes = {
            "finetuned": replace(base_train, epochs=config.finetune_epochs,
                                 lr=config.finetune_lr, init_checkpoint=str(shipped)),
            "scratch": replace(base_train, epochs=config.scratch_epochs),
        }
        for kind, recipe in recipes.items():
            run_dir = out / f"{kind}_{n}"
            train(recipe, train_dir, val_dir, run_dir, resume=True, progress=progress)
            runs[kind].append(run_dir / BEST_CHECKPOINT)
    models = {"base": create_backend("sqpdnet", checkpoint=shipped, precision="float32")}
    models |= {name: create_backend(name) for name in config.baselines}
    for kind, checkpoints in runs.items():
        for n, checkpoint in zip(config.pushes, checkpoints, strict=True):
            models[f"{kind}_{n}"] = create_backend("sqpdnet", checkpoint=checkpoint,
                                                   precision="float32")
    scores = evaluate_models(models, test_tuples, progress=progress)["models"]
    # from-bag names tuple i of a recording <push index>_00: the first n tuples came from the
    # recording's first (largest push index + 1) executed pushes
    recorded_pushes = [int(pool[n - 1].name.split("_")[0]) + 1 for n in config.pushes]
    result: dict[str, Any] = {"pushes": list(config.pushes), "recorded_pushes": recorded_pushes,
                              "base": _figures(scores["base"])}
    result |= {name: _figures(scores[name]) for name in config.baselines}
    for kind, checkpoints in runs.items():
        result[kind] = {name: [scores[f"{kind}_{n}"][name] for n in config.pushes]
                        for name in FIGURES}
        result[kind]["checkpoints"] = [str(c) for c in checkpoints]
    result |= {"num_test_tuples": len(test_tuples), "num_val_tuples": num_val,
               "num_recorded_tuples": len(paths), "config": asdict(config)}
    return result
