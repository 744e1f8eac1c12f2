"""Lifting φ(x) = [x ; φ_NN(x) − φ_NN(0)] and its left inverses (learned φ_L or exact projection).

Because φ_NN(0) is subtracted, φ(0) = 0 exactly: the equilibrium stays at the origin (z = 0 ⇔ x = 0).
All maps are batched over a leading model dimension E.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from arm_imitation.errors import ConfigError

from .nets import BatchedMLP

DECODERS = ("learned", "projection")


class Embedding(nn.Module):
    """φ: (E, ..., n_x) -> (E, ..., n_z), φ(x) = [x ; φ_NN(x) − φ_NN(0)], n_z ≥ n_x.

    With n_z == n_x there is no network and φ is the identity.
    """

    def __init__(
        self,
        n_models: int,
        n_x: int,
        n_z: int,
        hidden: Sequence[int] = (50, 50),
        activation: str = "relu",
        generators: Sequence[torch.Generator] | None = None,
    ):
        super().__init__()
        if n_z < n_x:
            raise ConfigError(f"lifted dimension n_z={n_z} must be >= state dimension n_x={n_x}")
        self.n_models, self.n_x, self.n_z = n_models, n_x, n_z
        self.net = None
        if n_z > n_x:
            self.net = BatchedMLP(n_models, [n_x, *hidden, n_z - n_x], activation, generators=generators)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.net is None:
            return x
        zero = torch.zeros(x.shape[0], 1, self.n_x, dtype=x.dtype, device=x.device)
        offset = self.net(zero).reshape(x.shape[0], *([1] * (x.dim() - 2)), self.n_z - self.n_x)
        return torch.cat([x, self.net(x) - offset], dim=-1)


class LearnedDecoder(nn.Module):
    """φ_L: (E, ..., n_z) -> (E, ..., n_x), an MLP; anchored (φ_L(z) − φ_L(0), so φ_L(0) = 0) by default."""

    def __init__(
        self,
        n_models: int,
        n_z: int,
        n_x: int,
        hidden: Sequence[int] = (50, 50),
        activation: str = "relu",
        generators: Sequence[torch.Generator] | None = None,
        *,
        anchored: bool = True,
    ):
        super().__init__()
        self.n_models, self.n_x, self.n_z, self.anchored = n_models, n_x, n_z, anchored
        self.net = BatchedMLP(n_models, [n_z, *hidden, n_x], activation, generators=generators)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        out = self.net(z)
        if not self.anchored:
            return out
        zero = torch.zeros(z.shape[0], 1, self.n_z, dtype=z.dtype, device=z.device)
        return out - self.net(zero).reshape(z.shape[0], *([1] * (z.dim() - 2)), self.n_x)


class ProjectionDecoder(nn.Module):
    """Exact left inverse [I 0]: (E, ..., n_z) -> (E, ..., n_x), z ↦ z[..., :n_x]. No parameters."""

    def __init__(self, n_x: int):
        super().__init__()
        self.n_x = n_x

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return z[..., : self.n_x]


def make_decoder(
    kind: str,
    n_models: int,
    n_z: int,
    n_x: int,
    hidden: Sequence[int] = (50, 50),
    generators: Sequence[torch.Generator] | None = None,
    *,
    activation: str = "relu",
    anchored: bool = True,
) -> nn.Module:
    """Decoder by name: "learned" (φ_L MLP) or "projection" ([I 0])."""
    if kind == "learned":
        return LearnedDecoder(n_models, n_z, n_x, hidden, activation, generators, anchored=anchored)
    if kind == "projection":
        return ProjectionDecoder(n_x)
    raise ConfigError(f"unknown decoder {kind!r}; valid: {list(DECODERS)}")
