"""Push dynamics: the model contract, multi-step rollouts, request validation and the backends."""

from sqpd_core.dynamics.interface import DynamicsModel, ObjectSet, PushBatch
from sqpd_core.dynamics.registry import available_backends, create_backend
from sqpd_core.dynamics.rollout import (
    ActionFrame,
    PredictRequest,
    RequestError,
    flat_poses,
    parse_request,
    rollout,
)

__all__ = [
    "ActionFrame",
    "DynamicsModel",
    "ObjectSet",
    "PredictRequest",
    "PushBatch",
    "RequestError",
    "available_backends",
    "create_backend",
    "flat_poses",
    "parse_request",
    "rollout",
]
