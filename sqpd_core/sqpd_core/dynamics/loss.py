"""The training loss of the learned push dynamics models (appendix C.2, eq. 11).

Per ego sample, averaged over the batch::

    |dxy_gt - dxy_pred|^2  [m^2]  +  w * d(dtheta_gt, dtheta_pred),   w = 0.1

with ``d = 1 - cos(dtheta_gt - dtheta_pred)`` (``orientation_loss='cosine'``, the paper),
``(1 - cos)^2`` (``'squared_cosine'``, what the reference code trains; its gradient vanishes like
``dtheta^3`` near the optimum), or the symmetry-aware ``(1 - cos(n delta)) / n^2``
(``'symmetric'``) where ``n`` is the object's yaw symmetry order
(:func:`~sqpd_core.superquadrics.symmetry.yaw_symmetry_order`): a box's turn by 180 deg (90 deg
for a square footprint) costs nothing, and an upright round cylinder (``n = 0``), whose spin about
its axis leaves its shape unchanged and is chaotic in the simulator, has no orientation term at
all. Near the optimum every ``n >= 1`` gives ``delta^2 / 2``, the same scale as ``'cosine'``.
The cosine is computed as ``1 - <(cos, sin)_gt, (cos, sin)_pred>``, without an ``atan2``, and
``cos(n delta)`` from it by the double-angle formula.
"""

from __future__ import annotations

import torch

__all__ = ["ORIENTATION_LOSSES", "push_loss"]

from sqpd_core.dynamics.train_config import ORIENTATION_LOSSES


def push_loss(
    position: torch.Tensor,
    direction: torch.Tensor,
    target: torch.Tensor,
    *,
    orientation_weight: float,
    orientation_loss: str = "cosine",
    yaw_order: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Loss of B ego predictions (see the module docstring).

    Args:
        position: (B, 2) float32 predicted ``(dx, dy)`` [m], in the model's frame.
        direction: (B, 2) float32 predicted unit ``(cos, sin)`` of ``dtheta``.
        target: (B, 3) float32 labels ``(dx [m], dy [m], dtheta [rad])``, same frame.
        orientation_weight: w (the position term is in m^2, the orientation term unitless).
        orientation_loss: 'cosine', 'squared_cosine' or 'symmetric'.
        yaw_order: (B,) int64 yaw symmetry orders in {0, 1, 2, 4}; needed by 'symmetric'.

    Returns:
        0-d float32 tensors: total loss, mean squared position error [m^2], mean orientation
        term (unitless).
    """
    position_error = (position - target[:, :2]).square().sum(dim=-1)
    cosine = (direction[:, 0] * torch.cos(target[:, 2])
              + direction[:, 1] * torch.sin(target[:, 2]))
    if orientation_loss == "symmetric":
        if yaw_order is None:
            raise ValueError("orientation_loss 'symmetric' needs yaw_order")
        orientation_error = _symmetric_error(cosine, yaw_order)
    elif orientation_loss == "cosine":
        orientation_error = 1.0 - cosine
    else:
        orientation_error = (1.0 - cosine).square()
    total = position_error + orientation_weight * orientation_error
    return total.mean(), position_error.mean(), orientation_error.mean()


def _symmetric_error(cosine: torch.Tensor, order: torch.Tensor) -> torch.Tensor:
    """(B,) ``(1 - cos(n delta)) / n^2`` from (B,) ``cos delta``, (B,) int64 ``n``; 0 if n = 0."""
    cos2 = 2.0 * cosine.square() - 1.0
    cos4 = 2.0 * cos2.square() - 1.0
    zero = torch.zeros_like(cosine)
    return torch.where(order == 1, 1.0 - cosine,
                       torch.where(order == 2, (1.0 - cos2) / 4.0,
                                   torch.where(order == 4, (1.0 - cos4) / 16.0, zero)))
