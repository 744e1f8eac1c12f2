"""LKIS baseline (Takeishi et al. 2017): learned Koopman invariant subspace, no stability guarantee.

An embedding g = φ (here the same φ(x) = [x ; φ_NN(x) − φ_NN(0)] as M1, so the comparison changes
only the linear part) and a reconstruction network h = φ_L. For every batch the Koopman matrix is the
least-squares fit of the embedded pairs, K = argmin Σ_b w_b Σ_t |z_{t+1} − K z_t|² + ridge |K|²
(the pseudo-inverse solution Y1 Y0⁺, ridge-regularised; w_b = 1 / number of pairs of trajectory b),
computed differentiably, and the loss is
    pred = Σ_b mean_t |z_{t+1} − K z_t|²  (linear prediction in feature space)
    re   = Σ_b mean_t |x_t − h(g(x_t))|²  (reconstruction),   total = pred + alpha_rec · re.
After training, ``freeze(X, mask)`` fixes K from the full training set; the model is then simulated
like M1 (z_0 = φ(x_0), z_{t+1} = K z_t, x_t = φ_L(z_t)). K may have spectral radius ≥ 1.
Batched over E models (leading dimension), float64. The paper's delay embedding is not used: the
LASA state [pos; vel] is already a full state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from arm_imitation.errors import ConfigError, DataShapeError

from .base import Autonomous, LiftedModel, reduce_masked, seeds_of
from .converse import least_squares_A
from .embedding import DECODERS
from .fit import adam_full_batch, warmup_cosine
from .nets import ACTIVATIONS, make_generators
from .rollout import apply_matrix, check_trajectories


@dataclass
class LKISConfig:
    """A batch of LKIS models. Fields as M1Config (n_models, n_x, n_z, hidden, activation,
    alpha_rec, decoder, anchor_decoder, seed) plus ridge: the Tikhonov term added to the Gram
    matrix of the least-squares K (the Gram is a sum over trajectories of per-trajectory means)."""

    n_models: int
    n_x: int
    n_z: int = 20
    hidden: tuple[int, ...] = (50, 50)
    activation: str = "relu"
    alpha_rec: float = 1e3
    decoder: str = "learned"
    anchor_decoder: bool = True
    ridge: float = 1e-6
    seed: int | tuple[int, ...] = 0

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        if not isinstance(self.seed, int):
            self.seed = tuple(int(s) for s in self.seed)
            if len(self.seed) != self.n_models:
                raise ConfigError(f"seed must be an int or {self.n_models} ints, got {len(self.seed)}")
        if self.n_models < 1 or self.n_x < 1 or self.n_z < self.n_x or any(h < 1 for h in self.hidden):
            raise ConfigError(
                f"need n_models, n_x, hidden widths >= 1 and n_z >= n_x; got {self.n_models}, "
                f"{self.n_x}, {self.hidden}, n_z={self.n_z}"
            )
        if self.activation not in ACTIVATIONS:
            raise ConfigError(f"unknown activation {self.activation!r}; valid: {sorted(ACTIVATIONS)}")
        if self.decoder not in DECODERS:
            raise ConfigError(f"unknown decoder {self.decoder!r}; valid: {list(DECODERS)}")
        if not (self.alpha_rec >= 0 and self.ridge >= 0):
            raise ConfigError(f"need alpha_rec >= 0 and ridge >= 0, got {self.alpha_rec}, {self.ridge}")

    def seeds(self) -> tuple[int, ...]:
        """One seed per model."""
        return seeds_of(self)


def weighted_pairs(Z: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Pair rows (Z0, Z1) each (E, B·(T−1), N), scaled by sqrt(w_b) and zeroed where a pair is invalid,
    so that plain least squares on them minimises Σ_b mean_t |z_{t+1} − K z_t|²."""
    pair = mask[:, :, 1:] & mask[:, :, :-1]
    w = pair.to(Z.dtype) / pair.sum(-1, keepdim=True).clamp(min=1).to(Z.dtype)
    s = w.sqrt().unsqueeze(-1)
    E, N = Z.shape[0], Z.shape[-1]
    return (Z[:, :, :-1] * s).reshape(E, -1, N), (Z[:, :, 1:] * s).reshape(E, -1, N)


class LKIS(Autonomous, LiftedModel):
    """Batch of E LKIS models: φ (``embedding``), φ_L (``decoder``), buffers K (E, N, N) and frozen (E,)."""

    name = "lkis"

    def __init__(self, config: LKISConfig):
        super().__init__()
        self.config = config
        gens = make_generators(config.seeds())
        self._build_lifting(gens)
        self.register_buffer("K", torch.zeros(config.n_models, config.n_z, config.n_z, dtype=torch.float64))
        self.register_buffer("frozen", torch.zeros(config.n_models, dtype=torch.bool))

    def koopman_matrix(self, Z: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Differentiable least-squares K (E, N, N) from lifted trajectories Z (E, B, T, N), mask (E, B, T)."""
        Z0, Z1 = weighted_pairs(Z, mask)
        return least_squares_A(Z0, Z1, self.config.ridge)

    @torch.no_grad()
    def freeze(self, X: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Fix K from training trajectories X (E, B, T, n_x) (see loss_terms); returns K (E, N, N)."""
        X, mask = check_trajectories(X, mask, self.n_models, self.config.n_x)
        self.K.copy_(self.koopman_matrix(self.encode(X), mask))
        self.frozen.fill_(True)
        return self.K

    def A(self) -> torch.Tensor:
        """(E, N, N) frozen Koopman matrix (no stability guarantee). ConfigError before ``freeze``."""
        if not bool(self.frozen.all()):
            raise ConfigError("LKIS has no Koopman matrix yet: call freeze(X, mask) on the training data")
        return self.K

    def loss_terms(
        self, X: torch.Tensor, mask: torch.Tensor | None = None, *, U=None, U_label=None
    ) -> dict[str, torch.Tensor]:
        """Per-model terms, each (E,): "pred", "re", "total" = pred + alpha_rec · re (module docstring),
        with K the batch's own least-squares matrix. X (E, B, T, n_x), mask (E, B, T) bool or None."""
        if U is not None or U_label is not None:
            raise DataShapeError("LKIS is autonomous: loss() takes no inputs U / U_label")
        X, mask = check_trajectories(X, mask, self.n_models, self.config.n_x)
        Z = self.encode(X)
        K = self.koopman_matrix(Z, mask)
        pair = mask[:, :, 1:] & mask[:, :, :-1]
        pred = reduce_masked(((Z[:, :, 1:] - apply_matrix(K, Z[:, :, :-1])) ** 2).sum(-1), pair, "mean")
        re = reduce_masked(((X - self.decode(Z)) ** 2).sum(-1), mask, "mean")
        return {"pred": pred, "re": re, "total": pred + self.config.alpha_rec * re}

    def loss(self, X: torch.Tensor, mask: torch.Tensor | None = None, *, U=None, U_label=None) -> torch.Tensor:
        """Scalar total loss summed over models (see loss_terms)."""
        return self.loss_terms(X, mask, U=U, U_label=U_label)["total"].sum()

    def certificate(self) -> dict:
        """Spectral radius per model and a Lyapunov certificate where one exists (no guarantee). (see certificate.py)"""
        from .certificate import certificate

        return certificate(self)


@dataclass
class LKISTrainConfig:
    """Full-batch Adam: epochs, lr cosine-annealed to lr · lr_final_ratio (as the SKEL benchmark)."""

    epochs: int = 400
    lr: float = 3e-3
    lr_final_ratio: float = 1e-3

    def __post_init__(self) -> None:
        if not (self.epochs >= 1 and self.lr > 0 and 0 < self.lr_final_ratio <= 1):
            raise ConfigError(
                f"need epochs >= 1, lr > 0, 0 < lr_final_ratio <= 1; got "
                f"{self.epochs}, {self.lr}, {self.lr_final_ratio}"
            )


def train_lkis(model: LKIS, X: torch.Tensor, mask: torch.Tensor | None, cfg: LKISTrainConfig) -> list[float]:
    """Train on trajectories X (E, B, T, n_x) (full batch every epoch), then ``freeze`` K on them.

    Returns the loss per epoch divided by E.
    """
    history = adam_full_batch(
        model,
        lambda: model.loss(X, mask),
        cfg.epochs,
        cfg.lr,
        lambda ep: warmup_cosine(ep, cfg.epochs, 0, cfg.lr_final_ratio),
    )
    model.freeze(X, mask)
    if not np.isfinite(history[-1]):
        raise ConfigError(f"LKIS training diverged (final loss {history[-1]}); lower lr (got {cfg.lr})")
    return history
