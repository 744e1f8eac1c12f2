"""Constructive converse (Lyapunov -> (L, R)) and least-squares initialisation."""

import numpy as np
import pytest
import torch

from arm_imitation.errors import StabilityError
from arm_imitation.koopman.converse import (
    converse_stabilizable,
    converse_stable,
    least_squares_A,
    least_squares_AB,
    lqr_gain,
    lyapunov_P,
    shrink_to_schur,
)
from arm_imitation.koopman.m1 import M1, M1Config
from arm_imitation.koopman.stabilizable import stabilizable_triple
from arm_imitation.koopman.stable import stable_matrix


def _schur(kind, N, rng):
    """Random Schur matrices: generic, ρ = 0.999, non-normal (ill-conditioned eigenvectors), Jordan-like."""
    if kind == "generic":
        A = rng.normal(size=(N, N))
        return A * rng.uniform(0.05, 0.99) / np.abs(np.linalg.eigvals(A)).max()
    if kind == "near_one":
        A = rng.normal(size=(N, N))
        return A * 0.999 / np.abs(np.linalg.eigvals(A)).max()
    if kind == "nonnormal":
        V = rng.normal(size=(N, N)) @ np.diag(10 ** rng.uniform(-1, 1, N))
        lam = rng.uniform(-0.999, 0.999, N)
        lam[0] = 0.999
        return V @ np.diag(lam) @ np.linalg.inv(V)
    lam = rng.choice([0.9, 0.99, 0.999])
    return lam * np.eye(N) + rng.uniform(0.05, 0.3) * np.eye(N, k=1)  # Jordan-like, N <= 3


@pytest.mark.parametrize("kind", ["generic", "near_one", "nonnormal", "jordan"])
def test_converse_reproduces_schur_matrix(kind):
    rng = np.random.default_rng(["generic", "near_one", "nonnormal", "jordan"].index(kind))
    worst = 0.0
    for _ in range(25):
        N = int(rng.integers(2, 4 if kind == "jordan" else 12))
        A = _schur(kind, N, rng)
        L, R = converse_stable(A)
        assert L.shape == (2 * N, 2 * N) and torch.equal(R, torch.zeros(N, N, dtype=torch.float64))
        err = np.abs(stable_matrix(L, R).numpy() - A).max() / np.abs(A).max()
        worst = max(worst, err)
    assert worst < 1e-10, worst


def test_converse_batched_and_scaled():
    rng = np.random.default_rng(1)
    A = np.stack([_schur("generic", 5, rng) for _ in range(6)]).reshape(2, 3, 5, 5)
    for norm in (1e-3, 1.0, 1e3):
        L, R = converse_stable(torch.from_numpy(A), norm=norm)
        assert L.shape == (2, 3, 10, 10)
        assert np.abs(stable_matrix(L, R).numpy() - A).max() < 1e-12
        M = L @ L.transpose(-1, -2)
        assert torch.allclose(torch.linalg.matrix_norm(M, 2), torch.tensor(norm, dtype=torch.float64), rtol=1e-6)


def test_lyapunov_and_converse_reject_unstable():
    with pytest.raises(StabilityError, match="spectral radius"):
        lyapunov_P(np.diag([0.5, 1.0]))
    with pytest.raises(StabilityError):
        converse_stable(np.array([[1.01, 0.0], [0.0, 0.3]]))
    with pytest.raises(StabilityError, match="ill-conditioned"):
        converse_stable(0.999 * np.eye(4) + np.eye(4, k=1))  # pseudo-spectrum far outside the unit disc


def test_lyapunov_P_is_certificate():
    rng = np.random.default_rng(2)
    for _ in range(20):
        A = _schur("nonnormal", 6, rng)
        P = lyapunov_P(A)
        assert np.allclose(P - A.T @ P @ A, np.eye(6), atol=1e-8 * np.abs(P).max())
        assert np.linalg.eigvalsh(P)[0] > 0


def test_converse_stabilizable_reproduces_triple():
    rng = np.random.default_rng(3)
    for gain in ("S", "K"):
        for _ in range(10):
            N, m = 6, 2
            A = rng.normal(size=(N, N)) * 0.8  # open loop may be unstable
            B = rng.normal(size=(N, m))
            K = lqr_gain(A, B).numpy()
            L, R, Bt, S = converse_stabilizable(A, B, K)
            G = S if gain == "S" else torch.from_numpy(K)
            A2, B2, K2, Acl = stabilizable_triple(L, R, Bt, G, gain=gain)
            tol = 1e-10 * max(1.0, np.abs(A).max(), np.abs(K).max())
            assert np.abs(A2.numpy() - A).max() < tol and np.abs(K2.numpy() - K).max() < tol
            assert np.abs(Acl.numpy() - (A + B @ K)).max() < tol


def test_lqr_stabilises_dean_laplacian():
    """The unstable graph-Laplacian system of Dean et al. (docs/method.md), n = 3 and its tridiagonal n = 10."""
    for n in (3, 10):
        A = 1.01 * np.eye(n) + 0.01 * (np.eye(n, k=1) + np.eye(n, k=-1))
        assert np.abs(np.linalg.eigvals(A)).max() > 1
        K = lqr_gain(A, np.eye(n)).numpy()
        assert np.abs(np.linalg.eigvals(A + K)).max() < 1


def test_least_squares_recovers_exact_linear_data():
    g = torch.Generator().manual_seed(0)
    A = torch.randn(3, 4, 4, generator=g, dtype=torch.float64) * 0.4
    B = torch.randn(3, 4, 2, generator=g, dtype=torch.float64)
    Z0 = torch.randn(3, 50, 4, generator=g, dtype=torch.float64)
    V = torch.randn(3, 50, 2, generator=g, dtype=torch.float64)
    assert torch.allclose(least_squares_A(Z0, Z0 @ A.transpose(-1, -2)), A, atol=1e-12)
    A2, B2 = least_squares_AB(Z0, V, Z0 @ A.transpose(-1, -2) + V @ B.transpose(-1, -2))
    assert torch.allclose(A2, A, atol=1e-12) and torch.allclose(B2, B, atol=1e-12)
    big = shrink_to_schur(A * 10, 0.95)
    assert torch.allclose(torch.linalg.eigvals(big).abs().amax(-1), torch.full((3,), 0.95, dtype=torch.float64))
    small = torch.eye(4, dtype=torch.float64).expand(3, 4, 4) * 0.5
    assert torch.equal(shrink_to_schur(small), small)


def test_m1_set_A_from_least_squares():
    m = M1(M1Config(n_models=2, n_x=2, n_z=5, hidden=(6,), seed=0))
    target = torch.from_numpy(np.stack([_schur("near_one", 5, np.random.default_rng(s)) for s in range(2)]))
    m.set_A(target)
    assert torch.allclose(m.A().detach(), target, atol=1e-11)


def test_converse_with_rho_bound_reproduces_triple():
    rng = np.random.default_rng(4)
    N, m, gamma = 6, 2, 0.9
    for _ in range(10):
        A, B = rng.normal(size=(N, N)) * 0.8, rng.normal(size=(N, m))
        K = lqr_gain(A, B).numpy()
        Acl = shrink_to_schur(torch.from_numpy(A + B @ K)[None], 0.95 * gamma)[0].numpy()  # ρ < γ
        A = Acl - B @ K
        L, R, Bt, S = converse_stabilizable(A, B, K, rho_bound=gamma)
        A2, _, K2, Acl2 = stabilizable_triple(L, R, Bt, S, rho_bound=gamma)
        tol = 1e-9 * max(1.0, np.abs(A).max(), np.abs(K).max())
        assert np.abs(A2.numpy() - A).max() < tol and np.abs(K2.numpy() - K).max() < tol
        assert np.abs(Acl2.numpy() - Acl).max() < tol
