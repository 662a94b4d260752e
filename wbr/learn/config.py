"""The learned prior's configuration: one frozen dataclass, saved as JSON beside the weights."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from wbr.config import ConfigError, from_mapping, require
from wbr.errors import CheckpointError

#: The training methods (``LearnConfig.method``; ``wbr train --method`` lists them).
METHODS: tuple[str, ...] = ("unit", "cyclegan")


@dataclass(frozen=True)
class LearnConfig:
    """Architecture, data and training settings of one learned-prior model.

    Attributes:
        method: "unit" (VAE + GAN + latent cycle) or "cyclegan" (GAN + cycle consistency).
        robot: target robot name (problem file name).
        channels: channels of the three encoder levels (the decoder mirrors them).
        activation: hidden activation of the graph convolutions ("sigmoid" is the published one; it
            collapsed here, see the model cards, so the default is "leaky_relu"; outputs stay linear).
        window: frames per training window (multiple of 8).
        fps: frame rate of the representation (frames per second).
        batch_size: windows per domain per step.
        steps: optimiser steps.
        lr: Adam learning rate (generator and discriminator).
        lambda_adv: weight of the least-squares GAN generator term.
        lambda_rec: weight of the reconstruction term dec(enc(x_A), l_A) ~ x_A (UNIT; 0 for CycleGAN).
        lambda_kl: weight of the UNIT KL term 0.5 |mu|^2 (unit-variance posterior).
        latent_noise: standard deviation of the UNIT posterior (reparameterisation z = mu + s * eps).
        lambda_latent_cycle: weight of the UNIT latent cycle |enc(x_A) - enc(f_AB(x_A))|^2.
        lambda_cycle: weight of the CycleGAN cycle |x_A - f_BA(f_AB(x_A))|^2.
        bone_scale: (low, high) per-bone scale range of the synthetic human bodies.
        heldout_fraction: fraction of clips held out (never used in training).
        seed: seed of every random draw (split, bodies, batches, initialisation).
        checkpoint_every: steps between training checkpoints.
        log_every: steps between rows of the training curve.
    """

    method: str = "unit"
    robot: str = "talos"
    channels: tuple[int, int, int] = (16, 32, 64)
    activation: str = "leaky_relu"
    window: int = 64
    fps: float = 30.0
    batch_size: int = 16
    steps: int = 2000
    lr: float = 1e-3
    lambda_adv: float = 1.0
    lambda_rec: float = 100.0
    lambda_kl: float = 1e-3
    latent_noise: float = 0.1
    lambda_latent_cycle: float = 1.0
    lambda_cycle: float = 100.0
    bone_scale: tuple[float, float] = (0.8, 1.2)
    heldout_fraction: float = 0.2
    seed: int = 0
    checkpoint_every: int = 500
    log_every: int = 20

    def __post_init__(self) -> None:
        require(self.method in METHODS, "LearnConfig.method", f"one of {METHODS}", self.method)
        require(self.window % 8 == 0 and self.window > 0, "LearnConfig.window", "a positive multiple of 8", self.window)
        require(len(self.channels) == 3, "LearnConfig.channels", "3 values", self.channels)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict of every field."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "config") -> LearnConfig:
        """Build from a dict; unknown or ill-typed fields raise ``CheckpointError`` naming ``where``."""
        try:
            return from_mapping(cls, data)
        except ConfigError as exc:
            raise CheckpointError(f"{where}: {exc}") from exc

    def to_json(self) -> str:
        """JSON text of the config."""
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)
