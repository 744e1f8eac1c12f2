"""The weight Q of a closed loop's Lyapunov certificate, chosen so that V decreases on observed steps.

For a Schur A_CL (N, N), every Q ≻ 0 gives a Lyapunov matrix P ≻ 0 of the model through
P − A_CLᵀ P A_CL = Q, i.e. P = Σ_k (A_CLᵀ)ᵏ Q A_CLᵏ, and V(z) = zᵀPz falls by exactly zᵀQz along
every model step z → A_CL z. Q = I is the usual choice. Steps z → z⁺ of another system (the arm
under the policy, whose z⁺ differs from A_CL z by the model–plant error) may or may not lower V,
and which of them do depends on Q. Since P is linear in Q,

    V(z⁺) − V(z) = ⟨P, z⁺z⁺ᵀ − zzᵀ⟩ = ⟨Q, G(z⁺z⁺ᵀ) − G(zzᵀ)⟩,   G(X) = Σ_k A_CLᵏ X (A_CLᵀ)ᵏ,

so asking V to fall on observed steps is a linear classification of the rows in the cone of Q ≻ 0.
:func:`fit_weight` solves a smooth version of it: Q = (1 − ε) LLᵀ/‖L‖²_F + (ε/N) I (trace 1, λmin
≥ ε/N, so the model's certificate stays strict), with L minimising the sum over sets of steps of each
set's mean softplus of the relative change (V(z⁺) − V(z)) / (τ V(z)), by Adam from L = I, with P
from Q by doubling (:func:`lyapunov_sum`). Pure maths: no simulator here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from arm_imitation.errors import ConfigError, DataShapeError

from .converse import require_schur


@dataclass(frozen=True)
class WeightFitConfig:
    """eps: share of the identity in Q (λmin(Q) ≥ eps/N); temperature τ of the softplus (relative
    change of V); iters and lr of Adam."""

    eps: float = 1e-4
    temperature: float = 0.02
    iters: int = 400
    lr: float = 0.02

    def __post_init__(self) -> None:
        if not (0 < self.eps <= 1 and self.temperature > 0 and self.iters >= 1 and self.lr > 0):
            raise ConfigError(f"need eps in (0, 1], temperature > 0, iters >= 1, lr > 0; got {self}")


def doubling_passes(A: np.ndarray, tol: float = 1e-17, most: int = 64) -> int:
    """Passes of :func:`lyapunov_sum` after which Aᵏ, k ≥ 2^passes, has vanished (max |entry| ≤ tol)."""
    Aj = np.asarray(A, dtype=np.float64)
    for j in range(1, most + 1):
        Aj = Aj @ Aj
        if not np.abs(Aj).max() > tol:
            return j
    return most


def lyapunov_sum(A: torch.Tensor, Q: torch.Tensor, passes: int) -> torch.Tensor:
    """P = Σ_{k < 2^passes} (Aᵀ)ᵏ Q Aᵏ (the solution of P − AᵀPA = Q once Aᵏ has vanished) by doubling,
    P ← P + AⱼᵀPAⱼ, Aⱼ₊₁ = Aⱼ²: (N, N) matrix products only, differentiable in Q, and the same bits
    whatever the number of threads."""
    P, Aj = Q, A
    for _ in range(passes):
        P = P + Aj.T @ P @ Aj
        Aj = Aj @ Aj
    return P


def _weight(L: torch.Tensor, eps: float) -> torch.Tensor:
    N = L.shape[0]
    return (1.0 - eps) * (L @ L.T) / (L**2).sum() + (eps / N) * torch.eye(N, dtype=L.dtype)


def fit_weight(A: np.ndarray, steps, cfg: WeightFitConfig = WeightFitConfig()) -> np.ndarray:
    """Q (N, N) (symmetric, trace 1, λmin ≥ eps/N) for which V = zᵀPz, P − AᵀPA = Q, falls on as many
    of the observed steps as the smooth objective of the module docstring finds. ``steps``: one or
    more sets (z0, z1) of steps z0 → z1 (n, N); each set's mean enters the objective with the same
    weight, whatever its size. Rows that are not finite are left out. Raises StabilityError unless
    A (N, N) is Schur (ρ < 1)."""
    N = A.shape[0]
    require_schur(A, "the closed loop A whose certificate is weighed")
    sets = []
    for z0, z1 in steps:
        if z0.shape != z1.shape or z0.ndim != 2 or z0.shape[1] != N:
            raise DataShapeError(f"z0 and z1 must both be (n, {N}), got {z0.shape} and {z1.shape}")
        ok = np.all(np.isfinite(z0), axis=1) & np.all(np.isfinite(z1), axis=1)
        if ok.any():
            sets.append((torch.from_numpy(z0[ok]), torch.from_numpy(z1[ok])))
    A_t, passes = torch.from_numpy(np.asarray(A, dtype=np.float64)), doubling_passes(A)
    L = torch.eye(N, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([L], lr=cfg.lr)
    for _ in range(cfg.iters if sets else 0):
        P = lyapunov_sum(A_t, _weight(L, cfg.eps), passes)
        loss = sum(_softplus_change(P, z0, z1, cfg.temperature) for z0, z1 in sets)
        opt.zero_grad()
        loss.backward()
        opt.step()
    Q = _weight(L.detach(), cfg.eps).numpy()
    return 0.5 * (Q + Q.T)


def _softplus_change(P: torch.Tensor, z0: torch.Tensor, z1: torch.Tensor, temperature: float) -> torch.Tensor:
    """mean softplus((V(z1) − V(z0)) / (τ V(z0))) over one set of steps, V(z) = zᵀPz."""
    v0, v1 = ((z0 @ P) * z0).sum(-1), ((z1 @ P) * z1).sum(-1)
    return torch.nn.functional.softplus((v1 - v0) / (temperature * v0.clamp_min(1e-300))).mean()
