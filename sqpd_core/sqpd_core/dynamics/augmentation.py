"""Training-time noise augmentation of encoded scenes (as the authors' training)."""

from __future__ import annotations

import torch

from sqpd_core.dynamics.features import EXPONENTS, POSE, SHAPE, SceneFeatures
from sqpd_core.superquadrics import EXPONENT_MAX, EXPONENT_MIN

__all__ = ["augment"]


def augment(features: SceneFeatures, noise_std: float, generator: torch.Generator) -> SceneFeatures:
    """Multiplicative N(1, noise_std) noise, drawn per ego sample.

    Perturbs the pose entries (position, rotation) of every non-ego column and the shape entries
    (half-extents, exponents) of every column, the ego's own included (so the ego encoding,
    which is the diagonal column, gets the same shape noise); exponents are clipped back to
    [EXPONENT_MIN, EXPONENT_MAX]. Padding stays zero.

    Args:
        features: K scenes (un-augmented).
        noise_std: sigma of the factor (unitless).
        generator: the only source of randomness (CPU generator; the noise is moved to the
            features' device).

    Returns:
        The perturbed scenes (new tensors; ``features`` is unchanged).
    """
    objects = features.objects
    noise = 1.0 + noise_std * torch.randn(objects.shape, generator=generator,
                                          dtype=objects.dtype).to(objects.device)
    others = ~torch.eye(objects.shape[1], dtype=torch.bool, device=objects.device)
    factor = torch.ones_like(objects)
    factor[:, others, POSE] = noise[:, others, POSE]
    factor[..., SHAPE] = noise[..., SHAPE]
    noisy = objects * factor
    pair = features.mask[:, :, None] & features.mask[:, None, :]
    noisy[..., EXPONENTS] = torch.where(
        pair[..., None], noisy[..., EXPONENTS].clamp(EXPONENT_MIN, EXPONENT_MAX), 0.0)
    return SceneFeatures(noisy, features.action, features.mask)
