"""Dynamics backends by name: the one place that maps a `backend` parameter to a model."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sqpd_core.dynamics.interface import DynamicsModel
from sqpd_core.dynamics.static import StaticModel

_FACTORIES: dict[str, Callable[..., DynamicsModel]] = {
    "static": StaticModel,
}


def available_backends() -> list[str]:
    """Names accepted by :func:`create_backend`, sorted."""
    return sorted(_FACTORIES)


def create_backend(name: str, **options: Any) -> DynamicsModel:
    """Build the backend called ``name`` with its keyword ``options`` (e.g. a checkpoint path)."""
    try:
        factory = _FACTORIES[name]
    except KeyError:
        raise ValueError(
            f"unknown dynamics backend {name!r}; available: {', '.join(available_backends())}"
        ) from None
    return factory(**options)
