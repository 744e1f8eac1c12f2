"""Exact, differentiable lifted rollouts and trajectory-batch validation (batched over models E).

``power_rollout`` computes z_t = A^t z_0 for t = 0..T-1 by doubling: ceil(log2 T) batched matmuls
instead of T sequential ones, exact up to rounding (no eigendecomposition).
"""

from __future__ import annotations

import torch

from arm_imitation.errors import DataShapeError


def power_rollout(A: torch.Tensor, z0: torch.Tensor, T: int) -> torch.Tensor:
    """z_t = A^t z0.

    Args:
        A: (E, N, N).
        z0: (E, ..., N) initial lifted states.
        T: number of samples, t = 0..T-1 (T >= 1).

    Returns:
        (E, ..., T, N).
    """
    if T < 1:
        raise DataShapeError(f"rollout length T must be >= 1, got {T}")
    E, N = z0.shape[0], z0.shape[-1]
    lead = z0.shape[1:-1]
    flat = z0.reshape(E, 1, -1, N)  # (E, k, B, N), time-major so each doubling is one bmm
    B = flat.shape[2]
    P = A.transpose(-1, -2)  # (A^k)^T with k = current length; rows are z_t^T
    while flat.shape[1] < T:
        k = flat.shape[1]
        m = min(k, T - k)
        nxt = (flat[:, :m].reshape(E, m * B, N) @ P).reshape(E, m, B, N)
        flat = torch.cat([flat, nxt], dim=1)
        if flat.shape[1] < T:
            P = P @ P
    return flat.movedim(1, -2).reshape(E, *lead, T, N)


def apply_matrix(A: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """A z for every vector: A (E, N, M), z (E, ..., M) -> (E, ..., N)."""
    flat = z.reshape(z.shape[0], -1, z.shape[-1])
    return (flat @ A.transpose(-1, -2)).reshape(*z.shape[:-1], A.shape[-2])


def check_trajectories(
    X: torch.Tensor, mask: torch.Tensor | None, n_models: int, n_x: int, name: str = "X"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Validate (E, B, T, n_x) trajectories and an (E, B, T) bool mask (None = all valid).

    A trajectory's first sample (t = 0) must be valid if any sample is; padded samples are replaced
    by 0 (they may hold NaN) so they cannot poison gradients. Returns (X_clean, mask).
    """
    if X.dim() != 4 or X.shape[0] != n_models or X.shape[-1] != n_x:
        raise DataShapeError(f"{name} must be (E={n_models}, B, T, n_x={n_x}), got {tuple(X.shape)}")
    if X.dtype != torch.float64:
        raise DataShapeError(f"{name} must be float64, got {X.dtype}")
    if mask is None:
        mask = torch.ones(X.shape[:-1], dtype=torch.bool, device=X.device)
    if mask.shape != X.shape[:-1] or mask.dtype != torch.bool:
        raise DataShapeError(f"mask must be bool of shape {tuple(X.shape[:-1])}, got {mask.dtype} {tuple(mask.shape)}")
    if bool((mask.any(-1) & ~mask[..., 0]).any()):
        raise DataShapeError("every non-empty trajectory must have a valid first sample (mask[..., 0] True)")
    Xc = torch.where(mask.unsqueeze(-1), X, torch.zeros((), dtype=X.dtype, device=X.device))
    if not bool(torch.isfinite(Xc).all()):
        raise DataShapeError(f"{name} has non-finite values at valid (mask True) samples")
    return Xc, mask
