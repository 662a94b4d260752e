"""Loss terms of the learned prior: pure tensor functions (no state, no modules)."""

from __future__ import annotations

import torch


def lsgan_discriminator(real_scores: torch.Tensor, fake_scores: torch.Tensor) -> torch.Tensor:
    """L_D = 1/2 E[(D(real) - 1)^2] + 1/2 E[D(fake)^2] (least-squares GAN); scores (B,) -> scalar."""
    return 0.5 * torch.mean((real_scores - 1.0) ** 2) + 0.5 * torch.mean(fake_scores**2)


def lsgan_generator(fake_scores: torch.Tensor) -> torch.Tensor:
    """L_G = 1/2 E[(D(fake) - 1)^2]; scores (B,) -> scalar."""
    return 0.5 * torch.mean((fake_scores - 1.0) ** 2)


def pose_squared_error(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean over batch, frames and joints of the squared Euclidean distance |x_j - y_j|^2.

    x, y: (B, T, J, 3) -> scalar (squared units of x).
    """
    return torch.mean(torch.sum((x - y) ** 2, dim=-1))


def latent_kl_unit_variance(mu: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, s^2 I) || N(0, I)) up to a constant in mu: 1/2 |mu|^2, averaged per latent unit.

    UNIT (Liu et al. 2017) keeps the posterior variance fixed, so the variational term reduces to
    this penalty on the mean, while z = mu + s * eps is still sampled (reparameterisation).
    """
    return 0.5 * torch.mean(mu**2)


def latent_cycle(z_a: torch.Tensor, z_b: torch.Tensor) -> torch.Tensor:
    """Mean squared difference between two latent codes of the same shape -> scalar."""
    return torch.mean((z_a - z_b) ** 2)


def mean_joint_distance(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean per-joint Euclidean distance |x_j - y_j| (not per coordinate): (..., J, 3) -> scalar."""
    return torch.mean(torch.linalg.norm(x - y, dim=-1))
