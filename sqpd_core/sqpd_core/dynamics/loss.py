"""The training loss of the learned push dynamics models (appendix C.2, eq. 11).

Per ego sample, averaged over the batch::

    |dxy_gt - dxy_pred|^2  [m^2]  +  w * d(dtheta_gt, dtheta_pred),   w = 0.1

with ``d = 1 - cos(dtheta_gt - dtheta_pred)`` (``orientation_loss='cosine'``, the paper and the
default) or ``(1 - cos)^2`` (``'squared_cosine'``, what the reference code trains; its gradient
vanishes like ``dtheta^3`` near the optimum, which is why it is not the default). The cosine is
computed as ``1 - <(cos, sin)_gt, (cos, sin)_pred>``, without an ``atan2``.
"""

from __future__ import annotations

import torch

__all__ = ["ORIENTATION_LOSSES", "push_loss"]

#: Accepted ``orientation_loss`` forms.
ORIENTATION_LOSSES = ("cosine", "squared_cosine")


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
        position: (B, 2) float32 predicted ``(dx, dy)`` [m], in the model's frame.
        direction: (B, 2) float32 predicted unit ``(cos, sin)`` of ``dtheta``.
        target: (B, 3) float32 labels ``(dx [m], dy [m], dtheta [rad])``, same frame.
        orientation_weight: w (the position term is in m^2, the orientation term unitless).
        orientation_loss: 'cosine' or 'squared_cosine'.

    Returns:
        0-d float32 tensors: total loss, mean squared position error [m^2], mean orientation
        term (unitless).
    """
    position_error = (position - target[:, :2]).square().sum(dim=-1)
    cosine_error = 1.0 - (direction[:, 0] * torch.cos(target[:, 2])
                          + direction[:, 1] * torch.sin(target[:, 2]))
    orientation_error = cosine_error if orientation_loss == "cosine" else cosine_error.square()
    total = position_error + orientation_weight * orientation_error
    return total.mean(), position_error.mean(), orientation_error.mean()
