"""Dynamics backends by name: the one place that maps a `backend` parameter to a model.

It also owns the knowledge of which backends are learned (they take a checkpoint, a precision
and a thread count) and where their shipped checkpoints are: ``create_backend("sqpdnet")`` with
no checkpoint loads the one shipped in ``sqpd_core/assets``.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from sqpd_core.dynamics.checkpoints import shipped_checkpoint
from sqpd_core.dynamics.interface import DynamicsModel
from sqpd_core.dynamics.static import StaticModel

#: Backends that are trained networks: they accept ``checkpoint``, ``precision``,
#: ``num_threads`` and ``device``.
LEARNED_BACKENDS = ("sqpdnet", "mlp")
#: Inference precisions of the learned backends (here, not in the torch module, so that a node
#: can validate its parameters without importing torch). 'auto' is bfloat16 where the device
#: runs it natively (CPU AVX512-BF16 / AMX, CUDA compute capability >= 8), else float32.
PRECISIONS = ("auto", "float32", "bfloat16")
#: The precision of deployed models (loaded checkpoints, the dynamics_server default).
DEFAULT_PRECISION = "auto"
#: Devices a learned backend can run on.
DEVICES = ("cpu", "cuda")


def _learned(kind: str) -> Callable[..., DynamicsModel]:
    """Factory of a learned backend: ``(checkpoint=None, precision='auto', num_threads=None,
    device='cpu')`` -> the model in that checkpoint (None or '' = the shipped one), which must
    be of ``kind``."""

    def factory(checkpoint: str | Path | None = None, **options: Any) -> DynamicsModel:
        # Imported here so that the torch-free backends do not pay for importing torch.
        from sqpd_core.dynamics.sqpdnet import load_model

        path = Path(checkpoint) if checkpoint else shipped_checkpoint(kind)
        return load_model(path, expected_kind=kind, **options)

    return factory


_BUILTIN: dict[str, Callable[..., DynamicsModel]] = {
    "static": StaticModel,
    **{kind: _learned(kind) for kind in LEARNED_BACKENDS},
}
#: Backends other packages contribute (sim_bridge's ``pybullet``), loaded only when asked for.
PLUGIN_GROUP = "sqpd.dynamics_backends"


def _plugins() -> dict[str, Any]:
    return {e.name: e for e in entry_points(group=PLUGIN_GROUP)}


def available_backends() -> list[str]:
    """Names accepted by :func:`create_backend`, sorted."""
    return sorted(set(_BUILTIN) | set(_plugins()))


def torch_threads() -> int:
    """torch's intra-op thread count in this process (imports torch)."""
    import torch

    return int(torch.get_num_threads())


def cuda_available() -> bool:
    """Whether torch sees a CUDA device (imports torch)."""
    import torch

    return bool(torch.cuda.is_available())


def is_learned(name: str) -> bool:
    """Whether backend ``name`` is a trained network (takes checkpoint/precision/threads)."""
    return name in LEARNED_BACKENDS


def create_backend(name: str, **options: Any) -> DynamicsModel:
    """Build the backend called ``name`` with its keyword ``options``.

    Learned backends take ``checkpoint`` (None or '' = shipped), ``precision``, ``num_threads``
    and ``device``; the others take none of these, and passing them is an error.
    """
    plugins = _plugins()
    try:
        factory = _BUILTIN[name] if name in _BUILTIN else plugins[name].load()
    except KeyError:
        raise ValueError(
            f"unknown dynamics backend {name!r}; available: {', '.join(available_backends())}"
        ) from None
    return factory(**options)
