"""Free parameterization of Schur-stable matrices (Prop. 1 of Fan et al.).

``A = 2 (M11 + M22 + R - R^T)^{-1} M21`` with ``M = L L^T + eps I`` (2N x 2N) is Schur stable
for every ``L`` (2N x 2N) and ``R`` (N x N). All functions accept a leading batch dimension.
Use float64: with ``eps = 1e-8``, float32 cannot represent ``eps I`` next to ``L L^T``.
"""

from __future__ import annotations

import torch

DEFAULT_EPS = 1e-8


def stable_matrix(L: torch.Tensor, R: torch.Tensor, eps: float = DEFAULT_EPS) -> torch.Tensor:
    """Schur-stable matrix from free parameters.

    Args:
        L: (..., 2N, 2N) free matrix.
        R: (..., N, N) free matrix.
        eps: positive margin added to ``L L^T``.

    Returns:
        A: (..., N, N) with spectral radius < 1 for every input.
    """
    n = R.shape[-1]
    if L.shape[-1] != 2 * n or L.shape[-2] != 2 * n:
        raise ValueError(f"L must be (..., {2 * n}, {2 * n}) for R of size {n}, got {tuple(L.shape)}")
    eye = torch.eye(2 * n, dtype=L.dtype, device=L.device)
    M = L @ L.transpose(-1, -2) + eps * eye
    m11, m21, m22 = M[..., :n, :n], M[..., n:, :n], M[..., n:, n:]
    E = m11 + m22 + R - R.transpose(-1, -2)
    return 2.0 * torch.linalg.solve(E, m21)
