"""Fig. 6 scalability study: the system, the demonstrations, the LMI projection, tiny timed runs."""

import numpy as np
import pytest
import torch

from arm_imitation.errors import ConfigError
from arm_imitation.koopman.converse import least_squares_AB
from arm_imitation.paper import scalability as sc


def test_system_is_the_stated_tridiagonal_matrix():
    A, B = sc.laplacian_system(3)
    np.testing.assert_array_equal(A, [[1.01, 0.01, 0], [0.01, 1.01, 0.01], [0, 0.01, 1.01]])
    np.testing.assert_array_equal(B, np.eye(3))
    for n in (2, 5, 64):
        A, B = sc.laplacian_system(n)
        i, j = np.indices(A.shape)
        np.testing.assert_array_equal(A, np.where(i == j, 1.01, np.where(abs(i - j) == 1, 0.01, 0.0)))
        rho = np.abs(np.linalg.eigvals(A)).max()  # Toeplitz tridiagonal: 1.01 + 0.02 cos(π/(n+1)) > 1
        assert rho == pytest.approx(1.01 + 0.02 * np.cos(np.pi / (n + 1)), abs=1e-12) and rho > 1
    with pytest.raises(ConfigError):
        sc.laplacian_system(1)


def test_demonstrations_follow_the_dynamics_and_the_expert():
    cfg = sc.DemoConfig(T=10, samples_per_dim=5, seed=3)
    d = sc.make_demo(6, cfg)
    assert d.X.shape == (max(cfg.min_trajectories, 3), 10, 6)
    np.testing.assert_allclose(d.X_next, d.X @ d.A.T + d.U @ d.B.T, atol=1e-14)
    np.testing.assert_array_equal(d.X[:, 1:], d.X_next[:, :-1])
    np.testing.assert_allclose(d.U_label, d.X @ d.K_expert.T, atol=1e-14)
    assert np.abs(np.linalg.eigvals(d.A + d.B @ d.K_expert)).max() < 1
    assert sc.relative_imitation_error(d.K_expert, d.flat("X"), d.flat("U_label")) < 1e-28
    assert sc.relative_imitation_error(np.zeros((6, 6)), d.flat("X"), d.flat("U_label")) == pytest.approx(1.0)
    again = sc.make_demo(6, cfg)
    np.testing.assert_array_equal(again.U, d.U)
    A_hat, B_hat = least_squares_AB(*(torch.from_numpy(d.flat(k))[None] for k in ("X", "U", "X_next")))
    np.testing.assert_allclose(A_hat[0].numpy(), d.A, atol=1e-10)
    np.testing.assert_allclose(B_hat[0].numpy(), d.B, atol=1e-10)


def test_lmi_projection_satisfies_the_lmi_and_keeps_feasible_points():
    A, B = sc.laplacian_system(3)
    proj = sc.LMIProjector(A, B, margin=1e-3, solver="SCS", eps=1e-9)
    rng = np.random.default_rng(0)
    for _ in range(3):
        L, Q = proj(rng.standard_normal((3, 3)), rng.standard_normal((3, 3)))
        assert np.linalg.eigvalsh(sc.lmi_matrix(A, B, L, Q))[0] > 1e-3 - 1e-6
        assert np.linalg.eigvalsh(Q)[0] > 1 - 1e-6
        assert np.abs(np.linalg.eigvals(A + B @ L @ np.linalg.inv(Q))).max() < 1
    L, Q = proj(L, Q)  # projecting a feasible point returns it
    L2, Q2 = proj(L, Q)
    np.testing.assert_allclose(L2, L, atol=1e-5)
    np.testing.assert_allclose(Q2, Q, atol=1e-5)
    with pytest.raises(ConfigError, match="valid"):
        sc.LMIProjector(A, B, solver="MOSEK")


def test_tiny_timing_runs_converge_for_both_methods():
    demo = sc.make_demo(4, sc.DemoConfig(T=20, samples_per_dim=10, seed=1))
    cfg = sc.StudyConfig(tol=3e-2, max_iters=600, max_seconds=30.0)
    for method in sc.METHODS:
        r = sc.run_method(method, demo, cfg)
        assert r.converged and r.final_error <= 3e-2 and r.rho_true < 1, (method, r.final_error)
        assert r.iterations == len(r.errors) - 1 and r.seconds == r.times[-1] >= r.setup_seconds
        assert all(b >= a for a, b in zip(r.times, r.times[1:]))
    assert r.extra["lmi_min_eig"] > 0 and r.extra["ls_error_A"] < 1e-10
    with pytest.raises(ConfigError, match="valid"):
        sc.run_method("admm", demo, cfg)
    with pytest.raises(ConfigError, match="valid"):
        sc.StudyConfig(solver="ECOS")


def test_loglog_fit_recovers_a_power_law():
    ns = np.array([4, 8, 16, 32, 64])
    slope, icpt = sc.fit_loglog(ns, 0.02 * ns**2.5)
    assert slope == pytest.approx(2.5, abs=1e-12) and icpt == pytest.approx(np.log10(0.02), abs=1e-12)
    with pytest.raises(ConfigError):
        sc.fit_loglog([4, 4], [1.0, 2.0])
