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
set's mean softplus of the relative change (V(z⁺) − V(z)) / (τ V(z)), by Adam from L = I. Pure
maths: no simulator here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from arm_imitation.errors import ConfigError, DataShapeError


@dataclass(frozen=True)
class WeightFitConfig:
    """eps: share of the identity in Q (λmin(Q) ≥ eps/N); temperature τ of the softplus (relative
    change of V); iters and lr of Adam."""

    eps: float = 1e-3
    temperature: float = 0.02
    iters: int = 400
    lr: float = 0.02

    def __post_init__(self) -> None:
        if not (0 < self.eps <= 1 and self.temperature > 0 and self.iters >= 1 and self.lr > 0):
            raise ConfigError(f"need eps in (0, 1], temperature > 0, iters >= 1, lr > 0; got {self}")


def gram(A: np.ndarray, Z: np.ndarray) -> torch.Tensor:
    """G(z zᵀ) = Σ_k Aᵏ z zᵀ (Aᵀ)ᵏ for each row z of Z (n, N): (n, N, N), for a Schur A (N, N), by
    doubling (S ← S + Aⱼ S Aⱼᵀ, Aⱼ₊₁ = Aⱼ², each pass doubling the terms summed) until Aⱼ vanishes:
    small matrix products only, so the result does not depend on the number of threads."""
    Aj = torch.as_tensor(np.asarray(A, dtype=np.float64))
    z = torch.as_tensor(np.asarray(Z, dtype=np.float64))
    S = z[:, :, None] * z[:, None, :]
    for _ in range(64):
        S = S + Aj @ S @ Aj.T
        Aj = Aj @ Aj
        if not float(Aj.abs().max()) > 1e-17:
            break
    return S


def _weight(L: torch.Tensor, eps: float) -> torch.Tensor:
    N = L.shape[0]
    return (1.0 - eps) * (L @ L.T) / (L**2).sum() + (eps / N) * torch.eye(N, dtype=L.dtype)


def fit_weight(A: np.ndarray, steps, cfg: WeightFitConfig = WeightFitConfig()) -> np.ndarray:
    """Q (N, N) (symmetric, trace 1, λmin ≥ eps/N) for which V = zᵀPz, P − AᵀPA = Q, falls on as many
    of the observed steps as the smooth objective of the module docstring finds. ``steps``: one or
    more sets (z0, z1) of steps z0 → z1 (n, N); each set's mean enters the objective with the same
    weight, whatever its size. Rows that are not finite are left out. A (N, N) must be Schur (ρ < 1)."""
    N = A.shape[0]
    if not np.abs(np.linalg.eigvals(A)).max() < 1:
        raise ConfigError("the closed loop A must be Schur stable (spectral radius < 1) to weigh its certificate")
    terms = []
    for z0, z1 in steps:
        if z0.shape != z1.shape or z0.ndim != 2 or z0.shape[1] != N:
            raise DataShapeError(f"z0 and z1 must both be (n, {N}), got {z0.shape} and {z1.shape}")
        ok = np.all(np.isfinite(z0), axis=1) & np.all(np.isfinite(z1), axis=1)
        if ok.any():
            G0 = gram(A, z0[ok])
            terms.append((G0, gram(A, z1[ok]) - G0))
    L = torch.eye(N, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([L], lr=cfg.lr)
    for _ in range(cfg.iters if terms else 0):
        Q = _weight(L, cfg.eps)
        loss = sum(_softplus_change(G0, D, Q, cfg.temperature) for G0, D in terms)
        opt.zero_grad()
        loss.backward()
        opt.step()
    Q = _weight(L.detach(), cfg.eps).numpy()
    return 0.5 * (Q + Q.T)


def _softplus_change(G0: torch.Tensor, D: torch.Tensor, Q: torch.Tensor, temperature: float) -> torch.Tensor:
    """mean softplus((V(z⁺) − V(z)) / (τ V(z))) over one set of steps, V(z) = ⟨Q, G0⟩, V(z⁺) − V(z) = ⟨Q, D⟩."""
    rel = (D * Q).sum((1, 2)) / (G0 * Q).sum((1, 2)).clamp_min(1e-300)
    return torch.nn.functional.softplus(rel / temperature).mean()
