"""M1 (SKEL): batched stable Koopman model z0 = φ(x0), z_{t+1} = A z_t, x_t = φ_L(z_t).

A = stable_matrix(L, R, eps) is Schur stable for every (L, R) (Prop. 1). E independent models live
in one module (leading dimension E of every parameter); the loss is summed over models, so one
backward trains all of them independently. Float64 throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from arm_imitation.errors import DataShapeError

from .base import Autonomous, LiftedModel, normalise_fields, reduce_masked, seeds_of, validate_common
from .converse import converse_stable
from .nets import batched_uniform, make_generators
from .rollout import check_trajectories, power_rollout
from .stable import stable_matrix


@dataclass
class M1Config:
    """Configuration of a batch of M1 models.

    n_models: E; n_x: state dimension; n_z: lifted dimension N (>= n_x); hidden: φ_NN and φ_L
    hidden widths; decoder: "learned" (φ_L) or "projection" ([I 0]); anchor_decoder: use
    φ_L(z) − φ_L(0); alpha_rec: weight α of the reconstruction term; init_range: L and R are drawn
    uniformly from it; seed: int (model e uses seed + e) or one seed per model.
    """

    n_models: int
    n_x: int
    n_z: int = 20
    hidden: tuple[int, ...] = (50, 50)
    activation: str = "relu"
    eps: float = 1e-8
    alpha_rec: float = 1e3
    decoder: str = "learned"
    anchor_decoder: bool = True
    init_range: tuple[float, float] = (0.0, 1.0)
    seed: int | tuple[int, ...] = 0

    def __post_init__(self) -> None:
        normalise_fields(self)
        validate_common(self)

    def seeds(self) -> tuple[int, ...]:
        """One seed per model."""
        return seeds_of(self)


class M1(Autonomous, LiftedModel):
    """Batch of E stable Koopman models (SKEL).

    Parameters: L (E, 2N, 2N), R (E, N, N), φ_NN (``embedding``) and φ_L (``decoder``) networks.
    """

    name = "m1"

    def __init__(self, config: M1Config):
        super().__init__()
        self.config = config
        n, E = config.n_z, config.n_models
        gens = make_generators(config.seeds())
        lo, hi = config.init_range
        self.L = nn.Parameter(batched_uniform((2 * n, 2 * n), lo, hi, gens, E))
        self.R = nn.Parameter(batched_uniform((n, n), lo, hi, gens, E))
        self._build_lifting(gens)

    def A(self) -> torch.Tensor:
        """(E, N, N) Schur-stable state matrix."""
        return stable_matrix(self.L, self.R, self.config.eps)

    def loss_terms(
        self, X: torch.Tensor, mask: torch.Tensor | None = None, *, U=None, U_label=None
    ) -> dict[str, torch.Tensor]:
        """Per-model terms of Eq. 13, each (E,), summed over trajectories.

        X: (E, B, T, n_x) trajectories (sample 0 is the start); mask: (E, B, T) bool (ragged
        trajectories, padding ignored, may be NaN) or None. "se" = mean_t |φ(x̃_t) − A^t φ(x̃_0)|²,
        "re" = mean_t |x̃_t − φ_L(φ(x̃_t))|², "total" = se + alpha_rec * re. U, U_label: must be None.
        """
        if U is not None or U_label is not None:
            raise DataShapeError("M1 is autonomous: loss() takes no inputs U / U_label")
        X, mask = check_trajectories(X, mask, self.n_models, self.config.n_x)
        Z = self.encode(X)
        Zsim = power_rollout(self.A(), Z[:, :, 0], X.shape[2])
        se = reduce_masked(((Z - Zsim) ** 2).sum(-1), mask, "mean")
        re = reduce_masked(((X - self.decode(Z)) ** 2).sum(-1), mask, "mean")
        return {"se": se, "re": re, "total": se + self.config.alpha_rec * re}

    def loss(self, X: torch.Tensor, mask: torch.Tensor | None = None, *, U=None, U_label=None) -> torch.Tensor:
        """Scalar J_SE + α J_RE summed over trajectories and models (see loss_terms)."""
        return self.loss_terms(X, mask, U=U, U_label=U_label)["total"].sum()

    @torch.no_grad()
    def set_A(self, A: torch.Tensor, *, norm: float = 1.0) -> None:
        """Overwrite (L, R) so that self.A() reproduces the Schur matrices A (E, N, N) (converse)."""
        L, R = converse_stable(A, self.config.eps, norm=norm)
        self.L.copy_(L)
        self.R.copy_(R)

    def certificate(self) -> dict:
        """JSON-serialisable stability certificate per model (see certificate.py)."""
        from .certificate import certificate

        return certificate(self)
