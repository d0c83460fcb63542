"""Dynamics backends by name: the one place that maps a `backend` parameter to a model."""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from sqpd_core.dynamics.interface import DynamicsModel
from sqpd_core.dynamics.static import StaticModel


def _learned(kind: str) -> Callable[..., DynamicsModel]:
    """Factory of a learned backend: ``(checkpoint, table_z=0.0, precision='float32',
    num_threads=None)`` -> the model in that checkpoint, which must be of ``kind``."""

    def factory(checkpoint: str | Path, **options: Any) -> DynamicsModel:
        # Imported here so that the torch-free backends do not pay for importing torch.
        from sqpd_core.dynamics.sqpdnet import load_model

        return load_model(checkpoint, expected_kind=kind, **options)

    return factory


_BUILTIN: dict[str, Callable[..., DynamicsModel]] = {
    "static": StaticModel,
    "sqpdnet": _learned("sqpdnet"),
    "mlp": _learned("mlp"),
}
#: Backends other packages contribute (sim_bridge's ``pybullet``), loaded only when asked for.
PLUGIN_GROUP = "sqpd.dynamics_backends"


def _plugins() -> dict[str, Any]:
    return {e.name: e for e in entry_points(group=PLUGIN_GROUP)}


def available_backends() -> list[str]:
    """Names accepted by :func:`create_backend`, sorted."""
    return sorted(set(_BUILTIN) | set(_plugins()))


def create_backend(name: str, **options: Any) -> DynamicsModel:
    """Build the backend called ``name`` with its keyword ``options`` (e.g. a checkpoint path)."""
    plugins = _plugins()
    try:
        factory = _BUILTIN[name] if name in _BUILTIN else plugins[name].load()
    except KeyError:
        raise ValueError(
            f"unknown dynamics backend {name!r}; available: {', '.join(available_backends())}"
        ) from None
    return factory(**options)
