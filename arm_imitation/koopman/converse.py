"""Constructive converse of Prop. 1/3 and least-squares initialisation (float64).

Given a Schur A: solve P − AᵀPA = Q ≻ 0, set M = [[P, AᵀP], [PA, P]] (so M11 = M22 = P,
M21 = PA, matching ``stable_matrix``), R = 0 and L = chol(M − εI); then stable_matrix(L, R, ε) = A
up to rounding ~ u·cond(P). Batched over leading dimensions; numpy/scipy for the factorizations.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg
import torch

from arm_imitation.errors import StabilityError

from .stable import DEFAULT_EPS

MAX_COND = 1e13


def _np(a) -> np.ndarray:
    return a.detach().cpu().numpy().astype(np.float64) if isinstance(a, torch.Tensor) else np.asarray(a, np.float64)


def spectral_radius(A) -> float:
    """ρ(A) = max |λ_i(A)| of a square A (N, N)."""
    return float(np.abs(np.linalg.eigvals(_np(A))).max())


def require_schur(A, what: str = "A") -> None:
    """Raise StabilityError unless ρ(A) < 1; ``what`` names the matrix in the message."""
    rho = spectral_radius(A)
    if not rho < 1:
        raise StabilityError(f"{what} is not Schur stable: spectral radius {rho:.6g} >= 1")


def lyapunov_P(A, Q=None) -> np.ndarray:
    """P with P − AᵀPA = Q (default I): A (N, N) -> P (N, N), symmetric. Raises StabilityError if ρ(A) ≥ 1."""
    A = _np(A)
    require_schur(A)
    Q = np.eye(A.shape[0]) if Q is None else _np(Q)
    with warnings.catch_warnings():  # ill-conditioning is judged by the callers (cond(M) check)
        warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
        P = scipy.linalg.solve_discrete_lyapunov(A.T, Q)
    if not np.isfinite(P).all():
        raise StabilityError("discrete Lyapunov solve failed (non-finite P)")
    return 0.5 * (P + P.T)


def _converse_one(A: np.ndarray, eps: float, norm: float, Q) -> tuple[np.ndarray, np.ndarray]:
    """(L (2N, 2N), R (N, N)) reproducing one Schur A (N, N)."""
    P = lyapunov_P(A, Q)
    PA = P @ A
    M = np.block([[P, PA.T], [PA, P]])
    ev = np.linalg.eigvalsh(M)
    if not ev[0] > 0 or ev[-1] / ev[0] > MAX_COND:
        raise StabilityError(
            f"Lyapunov certificate too ill-conditioned (cond(M) = {ev[-1] / ev[0]:.3g}); "
            f"A is numerically not Schur stable"
        )
    c = max(norm / ev[-1], 1e3 * eps / ev[0])
    L = np.linalg.cholesky(c * M - eps * np.eye(M.shape[0]))
    return L, np.zeros_like(A)


def converse_stable(A, eps: float = DEFAULT_EPS, *, norm: float = 1.0, Q=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Parameters (L, R) with stable_matrix(L, R, eps) = A.

    Args:
        A: (..., N, N) Schur-stable matrices (torch or numpy).
        eps: the model's ε.
        norm: M is scaled to spectral norm ``norm`` (raised if needed so that M − εI ≻ 1e3 ε).
        Q: (N, N) right-hand side of the Lyapunov equation (default I).

    Returns:
        L (..., 2N, 2N), R (..., N, N) = 0, float64 torch tensors.
    """
    A = _np(A)
    n = A.shape[-1]
    flat = A.reshape(-1, n, n)
    pairs = [_converse_one(a, eps, norm, Q) for a in flat]
    L = np.stack([p[0] for p in pairs]).reshape(*A.shape[:-2], 2 * n, 2 * n)
    R = np.stack([p[1] for p in pairs]).reshape(A.shape)
    return torch.from_numpy(L), torch.from_numpy(R)


def converse_stabilizable(
    A, B, K, eps: float = DEFAULT_EPS, *, norm: float = 1.0, rho_bound: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Parameters of Prop. 3 reproducing (A, B) with gain K (ρ(A + BK) must be < rho_bound).

    A (..., N, N), B (..., N, m), K (..., m, N) -> (L, R, B, S) with S = BᵀA, so that
    stabilizable_triple(L, R, B, S, gain="S", rho_bound=rho_bound) = (A, B, K, A + BK) (pass K
    itself for gain="K").
    """
    A, B, K = _np(A), _np(B), _np(K)
    L, R = converse_stable((A + B @ K) / rho_bound, eps, norm=norm)
    S = np.swapaxes(B, -1, -2) @ A
    return L, R, torch.from_numpy(B.copy()), torch.from_numpy(S)


def least_squares_A(Z0: torch.Tensor, Z1: torch.Tensor, ridge: float = 0.0) -> torch.Tensor:
    """argmin_A Σ |z1 − A z0|² + ridge |A|²: Z0, Z1 (E, n, N) pairs -> A (E, N, N)."""
    G = Z0.transpose(-1, -2) @ Z0 + ridge * torch.eye(Z0.shape[-1], dtype=Z0.dtype)
    return torch.linalg.solve(G, Z0.transpose(-1, -2) @ Z1).transpose(-1, -2)


def least_squares_AB(
    Z0: torch.Tensor, V: torch.Tensor, Z1: torch.Tensor, ridge: float = 0.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """argmin Σ |z1 − A z0 − B v|²: Z0, Z1 (E, n, N), V (E, n, m) -> A (E, N, N), B (E, N, m)."""
    AB = least_squares_A(torch.cat([Z0, V], -1), torch.cat([Z1, V], -1), ridge)
    N = Z0.shape[-1]
    return AB[:, :N, :N], AB[:, :N, N:]


def shrink_to_schur(A: torch.Tensor, rho_max: float = 0.999) -> torch.Tensor:
    """Scale each A (E, N, N) by min(1, rho_max / ρ(A)) so that ρ ≤ rho_max < 1."""
    rho = torch.linalg.eigvals(A).abs().amax(-1)
    return A * torch.clamp(rho_max / rho, max=1.0)[:, None, None]


def lqr_gain(A, B, Qw=None, Rw=None) -> torch.Tensor:
    """Stabilising K (u = K z, so A + BK is Schur) from the discrete Riccati equation.

    A (..., N, N), B (..., N, m); weights Qw (N, N) = I, Rw (m, m) = I. Raises StabilityError if the
    Riccati solve fails (pair not stabilizable).
    """
    A, B = _np(A), _np(B)
    n, m = A.shape[-1], B.shape[-1]
    Qw = np.eye(n) if Qw is None else _np(Qw)
    Rw = np.eye(m) if Rw is None else _np(Rw)
    out = []
    for a, b in zip(A.reshape(-1, n, n), B.reshape(-1, n, m)):
        try:
            P = scipy.linalg.solve_discrete_are(a, b, Qw, Rw)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise StabilityError(f"no stabilising LQR gain: {exc}") from exc
        out.append(-np.linalg.solve(Rw + b.T @ P @ b, b.T @ P @ a))
    return torch.from_numpy(np.stack(out).reshape(*A.shape[:-2], m, n))
