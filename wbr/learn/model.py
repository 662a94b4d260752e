"""Encoder, decoder and discriminator of the learned prior, and the ``create_model`` factory.

Tensors x (B, T, 18, 3) follow ``wbr.learn.features``: node 0 carries the root channel, nodes 1..17 the
root-relative joint positions divided by the body scale h. Bone lengths l (B, 17) are divided by h.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from wbr.learn.config import LearnConfig
from wbr.learn.features import path_matrix
from wbr.learn.graph import DirectedGraphConv, EdgeNodeGraphConv, TemporalConv, activation_fn, upsample_time
from wbr.skeleton import CANONICAL_PARENTS

#: Frames must be a multiple of this (three stride-2 temporal convolutions).
TEMPORAL_STRIDE = 8


def compose(directions: torch.Tensor, lengths: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
    """Network tensor x from bone directions, bone lengths and the root channel.

    Args:
        directions: (B, T, 17, 3) unit bone directions (heading frame).
        lengths: (B, 17) bone lengths (divided by h).
        root: (B, T, 3) root channel.

    Returns:
        (B, T, 18, 3): root channel on node 0, root-relative positions on nodes 1..17, each joint the
        sum of the bone vectors direction * length along its path from the root.
    """
    paths = torch.as_tensor(path_matrix(), dtype=directions.dtype, device=directions.device)
    rel = torch.einsum("jk,btkc->btjc", paths, directions * lengths[:, None, :, None])
    return torch.cat([root[:, :, None, :], rel[:, :, 1:, :]], dim=2)


def compose_one(directions: NDArray[np.floating], lengths: NDArray[np.floating], root: NDArray[np.floating]) -> torch.Tensor:
    """``compose`` of one motion given as arrays: directions (T, 17, 3), lengths (17,), root (T, 3)
    -> (1, T, 18, 3) float32."""
    return compose(
        torch.as_tensor(directions, dtype=torch.float32)[None],
        torch.as_tensor(lengths, dtype=torch.float32)[None],
        torch.as_tensor(root, dtype=torch.float32)[None],
    )


def bone_vectors(x: torch.Tensor) -> torch.Tensor:
    """(B, T, 17, 3) bone vectors (child - parent) of a network tensor x (B, T, 18, 3)."""
    rel = torch.cat([torch.zeros_like(x[:, :, :1]), x[:, :, 1:]], dim=2)
    parents = [p for p in CANONICAL_PARENTS if p >= 0]
    children = [c for c, p in enumerate(CANONICAL_PARENTS) if p >= 0]
    return rel[:, :, children] - rel[:, :, parents]


class Encoder(nn.Module):
    """enc(x) -> z: three directed graph convolutions interleaved with stride-2 temporal convolutions.

    (B, T, 18, 3) -> (B, T / 8, 18, C3). Does not see bone lengths. The last temporal convolution is
    linear: its output is the latent mean (UNIT) or the latent code (CycleGAN).
    """

    def __init__(self, channels: tuple[int, int, int], activation: str) -> None:
        super().__init__()
        c_in = (3, channels[0], channels[1])
        self.graph = nn.ModuleList(
            DirectedGraphConv(ci, co, CANONICAL_PARENTS, activation) for ci, co in zip(c_in, channels)
        )
        self.temporal = nn.ModuleList(TemporalConv(c, c, stride=2) for c in channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, 18, 3) -> (B, T / 8, 18, C3)."""
        for g, t in zip(self.graph, self.temporal):
            x = t(g(x))
        return x


class Decoder(nn.Module):
    """dec(z, l) -> x: three (upsample x2, temporal conv stride 1, edge/node graph conv) steps.

    The bone lengths enter every graph step as edge features. The linear output layer gives, per
    non-root joint, the direction of the bone ending there (normalised, times its length l_k,
    accumulated along the tree) and, on the root, the root channel. So the output bone lengths equal
    l exactly, by construction.
    """

    def __init__(self, channels: tuple[int, int, int], activation: str, residual: bool = False) -> None:
        super().__init__()
        c1, c2, c3 = channels
        c_in, c_out = (c3, c2, c1), (c2, c1, c1)
        self.temporal = nn.ModuleList(TemporalConv(ci, co, stride=1) for ci, co in zip(c_in, c_out))
        self.graph = nn.ModuleList(EdgeNodeGraphConv(c, 1, c, CANONICAL_PARENTS, activation) for c in c_out)
        self.out = nn.Linear(c1, 3)
        # The residual's skip path: a learned full-rate temporal filter (5 frames, the same for every
        # joint; one for the bone directions, one for the root channel), initialised to the identity.
        # The latent runs at 1/8 of the frame rate, so it cannot cancel frame-to-frame noise that a
        # plain skip would pass through; the filter can.
        self.skip_dirs = _identity_filter() if residual else None
        self.skip_root = _identity_filter() if residual else None

    def forward(self, z: torch.Tensor, lengths: torch.Tensor, source: torch.Tensor | None = None) -> torch.Tensor:
        """z (B, T / 8, 18, C3), lengths (B, 17) -> x (B, T, 18, 3).

        With ``source`` (B, T, 18, 3), the network tensor the latent was encoded from, the output is a
        residual on it: its unit bone directions and root channel are added to the output layer's
        before normalisation, so a zero output is rotation copy of the source (``LearnConfig.residual``).
        """
        for t, g in zip(self.temporal, self.graph):
            z = t(upsample_time(z, 2))
            edges = lengths[:, None, :, None].expand(-1, z.shape[1], -1, 1)
            z = g(z, edges)
        o = self.out(z)
        if source is not None:
            if self.skip_dirs is None or self.skip_root is None:
                raise ValueError("Decoder: a residual decode needs a decoder built with residual=True")
            skip = nn.functional.normalize(bone_vectors(source), dim=-1, eps=1e-6)
            o = o + torch.cat([_filter_time(self.skip_root, source[:, :, :1]), _filter_time(self.skip_dirs, skip)], dim=2)
        directions = nn.functional.normalize(o[:, :, 1:], dim=-1, eps=1e-6)
        return compose(directions, lengths, o[:, :, 0])


def _identity_filter(frames: int = 5) -> nn.Conv1d:
    """A 3 -> 3 channel temporal convolution over ``frames`` frames (edges replicated) that starts as the identity."""
    conv = nn.Conv1d(3, 3, kernel_size=frames, padding=frames // 2, padding_mode="replicate")
    with torch.no_grad():
        conv.weight.zero_()
        conv.weight[:, :, frames // 2] = torch.eye(3)
        if conv.bias is not None:  # always: Conv1d's bias is on by default
            conv.bias.zero_()
    return conv


def _filter_time(conv: nn.Conv1d, x: torch.Tensor) -> torch.Tensor:
    """``conv`` over frames of every joint: (B, T, J, 3) -> (B, T, J, 3)."""
    b, t, j, c = x.shape
    y = conv(x.permute(0, 2, 3, 1).reshape(b * j, c, t))
    return y.reshape(b, j, c, t).permute(0, 3, 1, 2)


class Discriminator(nn.Module):
    """D(x, l) -> score: like the encoder with edge/node graph convolutions (it sees l), then dense.

    (B, T, 18, 3), (B, 17) -> (B,). The final dense layer acts on the time-averaged features of all
    joints, so any window length (multiple of 8) is accepted.
    """

    def __init__(self, channels: tuple[int, int, int], activation: str) -> None:
        super().__init__()
        c_in = (3, channels[0], channels[1])
        self.graph = nn.ModuleList(
            EdgeNodeGraphConv(ci, 1, co, CANONICAL_PARENTS, activation) for ci, co in zip(c_in, channels)
        )
        self.temporal = nn.ModuleList(TemporalConv(c, c, stride=2) for c in channels)
        self.act = activation_fn(activation)
        self.dense = nn.Linear(len(CANONICAL_PARENTS) * channels[2], 1)

    def forward(self, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """(B, T, 18, 3), (B, 17) -> (B,) scores (real ~ 1, fake ~ 0)."""
        for g, t in zip(self.graph, self.temporal):
            edges = lengths[:, None, :, None].expand(-1, x.shape[1], -1, 1)
            x = self.act(t(g(x, edges)))
        return self.dense(x.mean(dim=1).flatten(1)).squeeze(-1)


class Retargeter(nn.Module):
    """The three networks of one learned prior: ``encoder``, ``decoder``, ``discriminator``."""

    def __init__(self, config: LearnConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = Encoder(config.channels, config.activation)
        self.decoder = Decoder(config.channels, config.activation, config.residual)
        self.discriminator = Discriminator(config.channels, config.activation)
        self.residual = config.residual

    def decode(self, z: torch.Tensor, lengths: torch.Tensor, source: torch.Tensor) -> torch.Tensor:
        """dec(z, l), a residual on ``source`` (the tensor z was encoded from) when ``config.residual``."""
        return self.decoder(z, lengths, source if self.residual else None)

    def translate(self, x: torch.Tensor, target_lengths: torch.Tensor) -> torch.Tensor:
        """f(x) = dec(enc(x), l_target), deterministic (the latent mean): (B, T, 18, 3) -> same."""
        return self.decode(self.encoder(x), target_lengths, x)


def create_model(config: LearnConfig) -> Retargeter:
    """A freshly initialised model for ``config`` (seeded from ``config.seed``)."""
    torch.manual_seed(config.seed)
    return Retargeter(config)


@dataclass(frozen=True)
class ModelSize:
    """Parameter counts of a model (encoder, decoder, discriminator)."""

    encoder: int
    decoder: int
    discriminator: int


def model_size(model: Retargeter) -> ModelSize:
    """Parameter counts of each network."""

    def count(m: nn.Module) -> int:
        return int(sum(int(np.prod(p.shape)) for p in m.parameters()))

    return ModelSize(count(model.encoder), count(model.decoder), count(model.discriminator))
