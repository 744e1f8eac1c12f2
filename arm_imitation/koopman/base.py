"""Shared pieces of the batched Koopman models M1 and M2: config checks, lifting, subsetting."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import torch
from torch import nn

from arm_imitation.errors import ConfigError, DataShapeError

from .embedding import DECODERS, Embedding, make_decoder
from .nets import ACTIVATIONS, select_models
from .rollout import apply_matrix, power_rollout

REDUCTIONS = ("mean", "sum")


def validate_common(cfg) -> None:
    """Checks shared by M1Config and M2Config (fields n_models, n_x, n_z, hidden, activation,
    decoder, eps, alpha_rec, init_range, seed)."""
    if cfg.n_models < 1 or cfg.n_x < 1:
        raise ConfigError(f"n_models and n_x must be >= 1, got {cfg.n_models}, {cfg.n_x}")
    if cfg.n_z < cfg.n_x:
        raise ConfigError(f"n_z={cfg.n_z} must be >= n_x={cfg.n_x}")
    if any(h < 1 for h in cfg.hidden):
        raise ConfigError(f"hidden widths must be >= 1, got {cfg.hidden}")
    if cfg.activation not in ACTIVATIONS:
        raise ConfigError(f"unknown activation {cfg.activation!r}; valid: {sorted(ACTIVATIONS)}")
    if cfg.decoder not in DECODERS:
        raise ConfigError(f"unknown decoder {cfg.decoder!r}; valid: {list(DECODERS)}")
    if not cfg.eps > 0 or not cfg.alpha_rec >= 0:
        raise ConfigError(f"need eps > 0 and alpha_rec >= 0, got eps={cfg.eps}, alpha_rec={cfg.alpha_rec}")
    lo, hi = cfg.init_range
    if not lo < hi:
        raise ConfigError(f"init_range must be (low, high) with low < high, got {cfg.init_range}")
    if not isinstance(cfg.seed, int) and len(cfg.seed) != cfg.n_models:
        raise ConfigError(f"seed must be an int or {cfg.n_models} ints, got {len(cfg.seed)}")


def normalise_fields(cfg) -> None:
    """Tuples for hidden and seed (so configs compare and serialise cleanly)."""
    cfg.hidden = tuple(int(h) for h in cfg.hidden)
    cfg.init_range = tuple(float(v) for v in cfg.init_range)
    if not isinstance(cfg.seed, int):
        cfg.seed = tuple(int(s) for s in cfg.seed)


def seeds_of(cfg) -> tuple[int, ...]:
    """One seed per model: int seed -> seed + e; a sequence is used as is."""
    if isinstance(cfg.seed, int):
        return tuple(cfg.seed + e for e in range(cfg.n_models))
    return cfg.seed


class Autonomous:
    """step/simulate of an autonomous lifted model z_{t+1} = A z_t (M1, LKIS, SOC).

    Subclasses provide ``A() -> (E, N, N)``, ``encode`` and ``decode``.
    """

    def step(self, z: torch.Tensor, v: torch.Tensor | None = None) -> torch.Tensor:
        """z_{t+1} = A z_t: (E, ..., N) -> (E, ..., N). Autonomous: v must be None."""
        if v is not None:
            raise DataShapeError(f"{type(self).__name__} is autonomous: step() takes no input v")
        return apply_matrix(self.A(), z)

    def simulate(self, x0: torch.Tensor, T: int) -> torch.Tensor:
        """x_t = decode(A^t encode(x0)), t = 0..T-1: x0 (E, B, n_x) -> (E, B, T, n_x)."""
        return self.decode(power_rollout(self.A(), self.encode(x0), T))


class LiftedModel(nn.Module):
    """Base for M1/M2: φ (``embedding``), φ_L (``decoder``), batched over E = config.n_models."""

    def _build_lifting(self, gens: Sequence[torch.Generator]) -> None:
        cfg = self.config
        self.n_models = cfg.n_models
        self.embedding = Embedding(cfg.n_models, cfg.n_x, cfg.n_z, cfg.hidden, cfg.activation, gens)
        self.decoder = make_decoder(
            cfg.decoder,
            cfg.n_models,
            cfg.n_z,
            cfg.n_x,
            cfg.hidden,
            gens,
            activation=cfg.activation,
            anchored=cfg.anchor_decoder,
        )

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """φ: (E, ..., n_x) -> (E, ..., N); φ(0) = 0."""
        return self.embedding(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """φ_L (or [I 0]): (E, ..., N) -> (E, ..., n_x)."""
        return self.decoder(z)

    def subset(self, indices: Sequence[int]):
        """New model of the same class holding copies of models ``indices`` (config updated)."""
        if not indices or not all(0 <= int(i) < self.n_models for i in indices):
            raise DataShapeError(f"indices must be non-empty and in [0, {self.n_models}), got {list(indices)}")
        new = select_models(self, indices)
        seeds = seeds_of(self.config)
        new.config = dataclasses.replace(self.config, n_models=len(indices), seed=tuple(seeds[i] for i in indices))
        return new


def reduce_masked(err: torch.Tensor, mask: torch.Tensor, reduction: str) -> torch.Tensor:
    """err, mask (E, B, T) -> (E,): "mean" = per-trajectory mean over valid t, summed over
    trajectories; "sum" = sum over valid samples."""
    zero = torch.zeros((), dtype=err.dtype, device=err.device)
    if reduction == "sum":
        return torch.where(mask, err, zero).sum(dim=(-1, -2))
    count = mask.sum(-1).clamp(min=1).to(err.dtype)
    return (torch.where(mask, err, zero).sum(-1) / count).sum(-1)
