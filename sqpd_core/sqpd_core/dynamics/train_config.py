"""The hyper-parameters of a dynamics training run (torch-free, so that the command line can
offer its defaults without importing torch)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from sqpd_core.dynamics.registry import LEARNED_BACKENDS

__all__ = ["LR_SCHEDULES", "ORIENTATION_LOSSES", "TrainConfig"]

#: Accepted ``orientation_loss`` forms (:func:`sqpd_core.dynamics.loss.push_loss`).
ORIENTATION_LOSSES = ("cosine", "squared_cosine", "symmetric")
#: Accepted ``lr_schedule`` values.
LR_SCHEDULES = ("constant", "cosine")


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one training run. The defaults are the recipe of the shipped SQPD-Net
    (``sqpd_core/assets/README.md``): appendix C.2's network, loss weight and learning rate, with
    the symmetry-aware orientation loss and a cosine schedule over 80 epochs of 32 scenes.

    Attributes:
        model: 'sqpdnet' (SE(2)-equivariant, object-frame inputs) or 'mlp' (world frame).
        epochs: total passes over the training split, counting epochs done before a resume.
        batch_size: scenes (push tuples) per optimiser step; each gives 1-4 ego samples.
        lr: Adam(W) learning rate (the peak one with a schedule).
        lr_schedule: 'constant', or 'cosine': the rate of epoch e (0-based) is
            ``lr * (1 + cos(pi e / epochs)) / 2`` (then ``epochs`` cannot change on resume).
        weight_decay: decoupled (AdamW) weight decay per step, relative; 0 = plain Adam.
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
        init_checkpoint: fine-tuning: start from this checkpoint's weights and normalisation
            (a ``best.pt`` / ``last.pt`` or a shipped one, of the same model and network
            config) instead of a seeded fresh network; '' = train from scratch.
    """

    model: str = "sqpdnet"
    epochs: int = 80
    batch_size: int = 32
    lr: float = 5e-4
    lr_schedule: str = "cosine"
    weight_decay: float = 0.0
    orientation_weight: float = 0.1
    orientation_loss: str = "symmetric"
    noise_std: float = 0.02
    grad_clip_norm: float | None = None
    seed: int = 1
    device: str = "cpu"
    num_threads: int | None = None
    eval_batch_size: int = 256
    init_checkpoint: str = ""

    def __post_init__(self) -> None:
        if self.model not in LEARNED_BACKENDS:
            raise ValueError(f"model: expected one of {LEARNED_BACKENDS}, got {self.model!r}")
        if self.orientation_loss not in ORIENTATION_LOSSES:
            raise ValueError(f"orientation_loss: expected one of {ORIENTATION_LOSSES}, "
                             f"got {self.orientation_loss!r}")
        for name in ("epochs", "batch_size", "eval_batch_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {getattr(self, name)}")
        if not (math.isfinite(self.lr) and self.lr > 0.0):
            raise ValueError(f"lr: expected a finite value > 0, got {self.lr}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule: expected one of {LR_SCHEDULES}, "
                             f"got {self.lr_schedule!r}")
        if not (math.isfinite(self.weight_decay) and 0.0 <= self.weight_decay < 1.0):
            raise ValueError(f"weight_decay: expected in [0, 1), got {self.weight_decay}")
        if not (math.isfinite(self.orientation_weight) and self.orientation_weight >= 0.0):
            raise ValueError(f"orientation_weight: expected >= 0, got {self.orientation_weight}")
        if not (0.0 <= self.noise_std < 0.5):
            raise ValueError(f"noise_std: expected in [0, 0.5), got {self.noise_std}")
        if self.grad_clip_norm is not None and not self.grad_clip_norm > 0.0:
            raise ValueError(f"grad_clip_norm: expected > 0 or None, got {self.grad_clip_norm}")
        if not re.fullmatch(r"cpu|cuda(:\d+)?", self.device):
            raise ValueError(f"device: expected 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"num_threads: expected >= 1 or None, got {self.num_threads}")

    def learning_rate(self, epoch: int) -> float:
        """The learning rate of 0-based ``epoch`` (see ``lr_schedule``)."""
        if self.lr_schedule == "cosine":
            return self.lr * (1.0 + math.cos(math.pi * epoch / self.epochs)) / 2.0
        return self.lr
