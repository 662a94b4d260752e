"""The learned prior's configuration: one frozen dataclass, saved as JSON beside the weights."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Any

from wbr.config import ConfigError, from_mapping, require
from wbr.errors import CheckpointError

#: Learning-rate schedules (``LearnConfig.lr_schedule``).
LR_SCHEDULES: tuple[str, ...] = ("constant", "cosine")


@dataclass(frozen=True)
class AugmentConfig:
    """What training does to each human window (``LearnConfig.augment``; robot windows are used as they are).

    Attributes:
        mirror: reflect left/right with probability 1/2.
        corrupt_fraction: fraction of the human windows whose network input is corrupted, in [0, 1]
            (the rest are read clean); the target is always the clean window.
        jitter_max_m: the jitter's standard deviation is drawn from U(0, jitter_max_m) (metres).
        missing_max: the fraction of lost (frame, joint) samples is drawn from U(0, missing_max).
        swap_prob: probability of one left/right arm swap in a corrupted window.
        swap_frames_max: a swap lasts U{2..swap_frames_max} frames.
        occlusion_prob: probability of one arm (either, 1/2 each) occluded in a corrupted window.
        occlusion_frames_max: an occlusion lasts U{5..occlusion_frames_max} frames.
    """

    mirror: bool = True
    corrupt_fraction: float = 0.7
    jitter_max_m: float = 0.03
    missing_max: float = 0.08
    swap_prob: float = 0.5
    swap_frames_max: int = 8
    occlusion_prob: float = 0.3
    occlusion_frames_max: int = 15

    def __post_init__(self) -> None:
        for name in ("corrupt_fraction", "swap_prob", "occlusion_prob"):
            v = getattr(self, name)
            require(0.0 <= v <= 1.0, f"AugmentConfig.{name}", "a probability in [0, 1]", v)
        require(self.jitter_max_m >= 0.0, "AugmentConfig.jitter_max_m", "metres >= 0", self.jitter_max_m)
        require(0.0 <= self.missing_max < 0.5, "AugmentConfig.missing_max", "a fraction in [0, 0.5)", self.missing_max)
        require(self.swap_frames_max >= 2, "AugmentConfig.swap_frames_max", "at least 2 frames", self.swap_frames_max)
        require(self.occlusion_frames_max >= 5, "AugmentConfig.occlusion_frames_max", "at least 5 frames",
                self.occlusion_frames_max)

    @property
    def corrupts(self) -> bool:
        """True when some inputs are corrupted."""
        return self.corrupt_fraction > 0.0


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
        residual: the decoder's output is a residual on the input's bone directions and root channel
            (``wbr.learn.model.Decoder``): an untrained network is rotation copy, and training learns
            what to change (denoise, restyle). Checkpoints written before this field are not residual.
        window: frames per training window (multiple of 8).
        fps: frame rate of the representation (frames per second).
        batch_size: windows per domain per step.
        steps: optimiser steps.
        lr: Adam learning rate (generator and discriminator), the schedule's start.
        lr_schedule: "constant", or "cosine": from ``lr`` down to ``lr * lr_final`` at the last step
            (half a cosine period).
        lr_final: the cosine schedule's last learning rate, as a fraction of ``lr``.
        lambda_adv: weight of the least-squares GAN generator term.
        lambda_rec: weight of the reconstruction term dec(enc(x_A), l_A) ~ x_A (UNIT; 0 for CycleGAN).
        lambda_kl: weight of the UNIT KL term 0.5 |mu|^2 (unit-variance posterior).
        latent_noise: standard deviation of the UNIT posterior (reparameterisation z = mu + s * eps).
        lambda_latent_cycle: weight of the UNIT latent cycle |enc(x_A) - enc(f_AB(x_A))|^2.
        lambda_cycle: weight of the CycleGAN cycle |x_A - f_BA(f_AB(x_A))|^2.
        bone_scale: (low, high) per-bone scale range of the synthetic human bodies.
        heldout_fraction: fraction of clips held out (never used in training).
        augment: what training does to the human windows (``wbr.learn.augment``).
        seed: seed of every random draw (split, bodies, batches, initialisation).
        checkpoint_every: steps between training checkpoints.
        log_every: steps between rows of the training curve.
    """

    method: str = "unit"
    robot: str = "talos"
    channels: tuple[int, int, int] = (16, 32, 64)
    activation: str = "leaky_relu"
    residual: bool = True
    window: int = 64
    fps: float = 30.0
    batch_size: int = 16
    steps: int = 1000
    lr: float = 1e-3
    lr_schedule: str = "cosine"
    lr_final: float = 0.05
    lambda_adv: float = 1.0
    lambda_rec: float = 100.0
    lambda_kl: float = 1e-3
    latent_noise: float = 0.1
    lambda_latent_cycle: float = 1.0
    lambda_cycle: float = 100.0
    bone_scale: tuple[float, float] = (0.8, 1.2)
    heldout_fraction: float = 0.2
    augment: AugmentConfig = AugmentConfig()
    seed: int = 0
    checkpoint_every: int = 500
    log_every: int = 20

    def __post_init__(self) -> None:
        require(self.method in METHODS, "LearnConfig.method", f"one of {METHODS}", self.method)
        require(self.window % 8 == 0 and self.window > 0, "LearnConfig.window", "a positive multiple of 8", self.window)
        require(self.lr_schedule in LR_SCHEDULES, "LearnConfig.lr_schedule", f"one of {LR_SCHEDULES}", self.lr_schedule)
        require(0.0 < self.lr_final <= 1.0, "LearnConfig.lr_final", "a fraction in (0, 1]", self.lr_final)
        require(len(self.channels) == 3, "LearnConfig.channels", "3 values", self.channels)

    def lr_at(self, step: int) -> float:
        """The learning rate of step ``step`` (0-based) under ``lr_schedule``."""
        if self.lr_schedule == "constant" or self.steps <= 1:
            return self.lr
        frac = min(max(step / (self.steps - 1), 0.0), 1.0)
        return self.lr * (self.lr_final + (1.0 - self.lr_final) * 0.5 * (1.0 + math.cos(math.pi * frac)))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict of every field."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "config") -> LearnConfig:
        """Build from a dict; unknown or ill-typed fields raise ``CheckpointError`` naming ``where``."""
        data = {"residual": False, **data}  # written before the field existed: not residual
        try:
            return from_mapping(cls, data)
        except ConfigError as exc:
            raise CheckpointError(f"{where}: {exc}") from exc

    def to_json(self) -> str:
        """JSON text of the config."""
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)
