"""Prop. 1 and Prop. 3 parameterizations: guarantees over random draws and scales 1e-3..1e3."""

import numpy as np
import pytest
import torch

from arm_imitation.koopman.stabilizable import (
    S_from_gain,
    gain_from_S,
    left_annihilator,
    paper_open_loop,
    stabilizable_triple,
)
from arm_imitation.koopman.stable import stable_matrix

SCALES = [1e-3, 1e-1, 1.0, 1e1, 1e3]


def _draw(seed, N, m, E=16):
    """Parameters with independent random scales in [1e-3, 1e3] per model and per matrix."""
    g = torch.Generator().manual_seed(seed)
    sc = 10 ** (torch.rand(4, E, 1, 1, generator=g, dtype=torch.float64) * 6 - 3)
    L = torch.randn(E, 2 * N, 2 * N, generator=g, dtype=torch.float64) * sc[0]
    R = torch.randn(E, N, N, generator=g, dtype=torch.float64) * sc[1]
    B = torch.randn(E, N, m, generator=g, dtype=torch.float64) * sc[2]
    S = torch.randn(E, m, N, generator=g, dtype=torch.float64) * sc[3]
    return L, R, B, S


def _rho(A):
    return torch.linalg.eigvals(A).abs().amax(-1)


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("N", [1, 3, 8, 20])
def test_stable_matrix_is_schur_at_every_scale(scale, N):
    g = torch.Generator().manual_seed(N)
    for dist in ("normal", "uniform"):
        if dist == "normal":
            L = torch.randn(50, 2 * N, 2 * N, generator=g, dtype=torch.float64) * scale
        else:
            L = torch.rand(50, 2 * N, 2 * N, generator=g, dtype=torch.float64) * scale
        R = torch.randn(50, N, N, generator=g, dtype=torch.float64) * scale
        A = stable_matrix(L, R)
        assert A.shape == (50, N, N) and A.dtype == torch.float64
        assert (_rho(A) < 1).all()


def test_stable_matrix_mixed_scales_and_gradients():
    for seed in range(5):
        L, R, _, _ = _draw(seed, 6, 2, E=64)
        assert (_rho(stable_matrix(L, R)) < 1).all()
    L = L.clone().requires_grad_()
    R = R.clone().requires_grad_()
    stable_matrix(L, R).pow(2).sum().backward()
    assert torch.isfinite(L.grad).all() and torch.isfinite(R.grad).all()


def test_stable_matrix_rejects_wrong_shapes():
    with pytest.raises(ValueError):
        stable_matrix(torch.zeros(4, 4, dtype=torch.float64), torch.zeros(3, 3, dtype=torch.float64))


def test_stable_matrix_gradcheck():
    g = torch.Generator().manual_seed(0)
    L = torch.randn(2, 6, 6, generator=g, dtype=torch.float64, requires_grad=True)
    R = torch.randn(2, 3, 3, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: stable_matrix(a, b), (L, R))


@pytest.mark.parametrize("N,m", [(2, 1), (4, 2), (10, 3), (20, 2), (5, 5)])
def test_stabilizable_triple_guarantees(N, m):
    for seed in range(4):
        L, R, B, S = _draw(100 * N + seed, N, m)
        A, B2, K, A_cl = stabilizable_triple(L, R, B, S)
        assert torch.equal(B2, B)
        assert (_rho(A_cl) < 1).all()
        res = torch.linalg.matrix_norm(A + B @ K - A_cl, 2)
        scale = (
            torch.linalg.matrix_norm(A, 2)
            + torch.linalg.matrix_norm(B, 2) * torch.linalg.matrix_norm(K, 2)
            + torch.linalg.matrix_norm(A_cl, 2)
        )
        assert (res <= 1e-13 * scale).all(), (res / scale).max()
        assert (res <= 1e-10 * torch.clamp(scale, min=1.0)).all()


@pytest.mark.parametrize("N,m", [(3, 1), (6, 2), (12, 4)])
def test_corrected_gain_equals_paper_form(N, m):
    """A = A_CL − BK with K = (BᵀB)⁻¹(BᵀA_CL − S) equals [B⊥; Bᵀ]⁻¹[B⊥ A_CL; S] (docs/method.md)."""
    g = torch.Generator().manual_seed(N)
    for _ in range(10):
        L = torch.randn(8, 2 * N, 2 * N, generator=g, dtype=torch.float64)
        R = torch.randn(8, N, N, generator=g, dtype=torch.float64)
        B = torch.randn(8, N, m, generator=g, dtype=torch.float64)
        S = torch.randn(8, m, N, generator=g, dtype=torch.float64)
        A, _, K, A_cl = stabilizable_triple(L, R, B, S)
        Bp = left_annihilator(B)
        assert Bp.shape == (8, N - m, N) and (Bp @ B).abs().max() < 1e-13
        assert torch.allclose(paper_open_loop(A_cl, B, S), A, rtol=0, atol=1e-10 * A.abs().max().item())
        assert torch.allclose(S_from_gain(A_cl, B, K), S, atol=1e-11 * S.abs().max().item())
        assert torch.allclose(S_from_gain(A_cl, B, K), B.transpose(-1, -2) @ A, atol=1e-10 * S.abs().max().item())


def test_gain_parameter_K_is_used_directly():
    L, R, B, S = _draw(7, 5, 2)
    K = torch.randn(16, 2, 5, dtype=torch.float64)
    A, _, K2, A_cl = stabilizable_triple(L, R, B, K, gain="K")
    assert torch.equal(K2, K)
    assert torch.allclose(A + B @ K, A_cl, atol=1e-12 * (1 + (B @ K).abs().max().item()))
    assert torch.allclose(gain_from_S(A_cl, B, S_from_gain(A_cl, B, K)), K, atol=1e-8 * K.abs().max().item())
    with pytest.raises(ValueError, match="valid"):
        stabilizable_triple(L, R, B, K, gain="P")


def test_stabilizable_gradients_finite():
    L, R, B, S = (t.clone().requires_grad_() for t in _draw(3, 6, 2))
    A, _, K, A_cl = stabilizable_triple(L, R, B, S)
    (A.pow(2).sum() + K.pow(2).sum() * 1e-6 + A_cl.sum()).backward()
    assert all(torch.isfinite(t.grad).all() for t in (L, R, B, S))
    assert np.isfinite(float(A.detach().abs().max()))


@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99])
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_rho_bound_is_a_guaranteed_decay_rate(gamma, scale):
    """ρ(A_CL) < γ for every parameter draw and scale; A + BK = A_CL still holds."""
    for seed in range(8):
        L, R, B, S = (t * scale for t in _draw(seed, 6, 2))
        A, _, K, A_cl = stabilizable_triple(L, R, B, S, rho_bound=gamma)
        assert (_rho(A_cl) < gamma).all()
        assert torch.allclose(A + B @ K, A_cl, rtol=0, atol=1e-9 * max(1.0, A.abs().max().item()))
