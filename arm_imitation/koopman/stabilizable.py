"""Free parameterization of stabilizable pairs (Prop. 3, with the corrected gain of docs/method.md).

A_CL = stable_matrix(L, R) is Schur stable; B (N x m) is free; the gain is either free (K) or
derived from the paper's free S: K = (BᵀB)⁻¹(Bᵀ A_CL − S). Then A = A_CL − B K, so A + B K = A_CL
exactly, and A equals the paper's [B⊥ ; Bᵀ]⁻¹ [B⊥ A_CL ; S]. All functions are batched over a
leading dimension and differentiable.
"""

from __future__ import annotations

import torch

from .stable import DEFAULT_EPS, stable_matrix


def gain_from_S(A_cl: torch.Tensor, B: torch.Tensor, S: torch.Tensor) -> torch.Tensor:
    """K = (BᵀB)⁻¹(Bᵀ A_CL − S): A_cl (..., N, N), B (..., N, m), S (..., m, N) -> (..., m, N)."""
    Bt = B.transpose(-1, -2)
    return torch.linalg.solve(Bt @ B, Bt @ A_cl - S)


def S_from_gain(A_cl: torch.Tensor, B: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Inverse of gain_from_S: S = Bᵀ A_CL − BᵀB K = Bᵀ A (..., m, N)."""
    Bt = B.transpose(-1, -2)
    return Bt @ A_cl - Bt @ B @ K


def stabilizable_triple(
    L: torch.Tensor,
    R: torch.Tensor,
    B: torch.Tensor,
    G: torch.Tensor,
    eps: float = DEFAULT_EPS,
    *,
    gain: str = "S",
    rho_bound: float = 1.0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Stabilizable (A, B) with its stabilising gain.

    Args:
        L: (..., 2N, 2N), R: (..., N, N) free parameters of A_CL (Prop. 1).
        B: (..., N, m) input matrix (full column rank).
        G: (..., m, N) free gain parameter: S (gain="S", the paper's) or K itself (gain="K").
        eps: margin of M = L Lᵀ + eps I.
        rho_bound: γ in (0, 1]; A_CL = γ · stable_matrix(L, R), so ρ(A_CL) < γ (a guaranteed decay
            rate per step; 1: Prop. 1 as in the paper).

    Returns:
        (A, B, K, A_CL) with A + B K = A_CL and ρ(A_CL) < rho_bound.
    """
    if gain not in ("S", "K"):
        raise ValueError(f"unknown gain parameter {gain!r}; valid: ['S', 'K']")
    A_cl = rho_bound * stable_matrix(L, R, eps)
    K = gain_from_S(A_cl, B, G) if gain == "S" else G
    return A_cl - B @ K, B, K, A_cl


def left_annihilator(B: torch.Tensor) -> torch.Tensor:
    """B⊥ (..., N−m, N) with full row rank and B⊥ B = 0, from a complete QR of B (..., N, m)."""
    m = B.shape[-1]
    Q, _ = torch.linalg.qr(B, mode="complete")
    return Q[..., :, m:].transpose(-1, -2)


def paper_open_loop(A_cl: torch.Tensor, B: torch.Tensor, S: torch.Tensor) -> torch.Tensor:
    """The paper's form A = [B⊥ ; Bᵀ]⁻¹ [B⊥ A_CL ; S] (Eq. of Prop. 3); for tests. (..., N, N)."""
    Bp = left_annihilator(B)
    lhs = torch.cat([Bp, B.transpose(-1, -2)], dim=-2)
    rhs = torch.cat([Bp @ A_cl, S], dim=-2)
    return torch.linalg.solve(lhs, rhs)
