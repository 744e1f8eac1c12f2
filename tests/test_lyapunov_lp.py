"""The convex program for the Lyapunov weight: V monotone along whole rollouts (koopman/lyapunov_lp.py)."""

from __future__ import annotations

import numpy as np
import pytest

from arm_imitation.errors import ConfigError, DataShapeError, StabilityError
from arm_imitation.koopman.converse import lyapunov_P
from arm_imitation.koopman.lyapunov_lp import LPFitConfig, _svec_rows, fit_weight_lp


def _sheared_rollouts(rng, N, n_roll, T, scale):
    """The model steps z -> 0.9 z; the 'plant' steps z -> 0.9 S z with a shear S (ρ = 0.9, ‖0.9 S‖ > 1):
    V = |z|² rises along most rollouts, while the quadratic form of the plant's own Lyapunov matrix,
    also a certificate of the model, falls along all of them."""
    A = 0.9 * np.eye(N)
    F = 0.9 * (np.eye(N) + 0.8 * np.eye(N, k=1))
    rollouts = []
    for _ in range(n_roll):
        z = [scale * rng.normal(size=N)]
        for _ in range(T - 1):
            z.append(F @ z[-1])
        rollouts.append((np.array(z), np.ones(T - 1, bool)))
    return A, rollouts


def _monotone(P, z, keep, rtol=1e-3):
    v = np.einsum("ti,ij,tj->t", z, P, z)
    return bool(np.diff(v)[keep].max() <= rtol * v[0])


@pytest.mark.parametrize("seed", range(6))
def test_the_program_makes_v_monotone_where_the_identity_does_not(seed):
    rng = np.random.default_rng(seed)
    N, scale = int(rng.integers(2, 5)), 10.0 ** rng.uniform(-3, 3)
    A, rollouts = _sheared_rollouts(rng, N, 12, 30, scale)
    P_I = lyapunov_P(A)
    assert sum(_monotone(P_I, z, k) for z, k in rollouts) < len(rollouts)
    Q = fit_weight_lp(A, rollouts)
    P = lyapunov_P(A, Q)
    assert all(_monotone(P, z, k) for z, k in rollouts)
    np.testing.assert_allclose(Q, Q.T, atol=0)
    assert np.trace(Q) == pytest.approx(1.0, rel=1e-12)
    assert np.linalg.eigvalsh(Q)[0] >= 0.999 * LPFitConfig().eps / N  # a strict certificate of the model
    assert max(abs(np.linalg.eigvals(A))) < 1 and np.linalg.eigvalsh(P - A.T @ P @ A)[0] > 0


def test_steps_a_push_acts_on_are_not_judged():
    rng = np.random.default_rng(7)
    A, rollouts = _sheared_rollouts(rng, 3, 6, 25, 1.0)
    z, keep = rollouts[0]
    z = z.copy()
    z[10:] *= 3.0  # a kick between samples 9 and 10: V jumps there whatever P
    keep = keep.copy()
    keep[9] = False
    P = lyapunov_P(A, fit_weight_lp(A, [(z, keep), *rollouts[1:]]))
    assert _monotone(P, z, keep) and not _monotone(P, z, np.ones_like(keep))


@pytest.mark.parametrize("seed", range(6))
def test_svec_rows_are_the_quadratic_forms(seed):
    rng = np.random.default_rng(seed)
    N = int(rng.integers(1, 6))
    a, b = rng.normal(size=(4, N)), rng.normal(size=(4, N))
    M = rng.normal(size=(N, N))
    X = M + M.T
    iu = np.triu_indices(N)
    want = np.einsum("bi,ij,bj->b", a, X, a) - np.einsum("bi,ij,bj->b", b, X, b)
    np.testing.assert_allclose(_svec_rows(a, b) @ X[iu], want, rtol=1e-12, atol=1e-12)


def test_single_steps_keep_v_falling_over_one_step():
    rng = np.random.default_rng(3)
    A, rollouts = _sheared_rollouts(rng, 3, 4, 20, 1.0)
    z0 = rng.normal(size=(200, 3))
    z1 = z0 @ (0.9 * (np.eye(3) + 0.8 * np.eye(3, k=1))).T
    P = lyapunov_P(A, fit_weight_lp(A, rollouts, [(z0, z1)]))
    assert np.mean(np.einsum("bi,ij,bj->b", z1, P, z1) < np.einsum("bi,ij,bj->b", z0, P, z0)) == 1.0


def test_refusals():
    A, rollouts = _sheared_rollouts(np.random.default_rng(0), 3, 2, 10, 1.0)
    with pytest.raises(StabilityError):
        fit_weight_lp(1.01 * np.eye(3), rollouts)
    with pytest.raises(DataShapeError):
        fit_weight_lp(A, [(rollouts[0][0][:, :2], rollouts[0][1])])
    with pytest.raises(DataShapeError):
        fit_weight_lp(A, [(rollouts[0][0], rollouts[0][1][:-1])])
    with pytest.raises(StabilityError):
        fit_weight_lp(A, rollouts, P_ref=-np.eye(3))
    bad_fields = {"margin": -1e-3, "step_decrease": 1.0, "eps": 0.0, "rows_per_round": 0, "rounds": 0, "give_up": 0.0}
    for bad in [{k: v} for k, v in {**bad_fields, "passes": 0}.items()]:
        with pytest.raises(ConfigError):
            LPFitConfig(**bad)


def test_a_rollout_no_certificate_can_fix_does_not_spoil_the_others():
    rng = np.random.default_rng(5)
    A, rollouts = _sheared_rollouts(rng, 3, 10, 25, 1.0)
    growing = np.array([1.1**t * np.ones(3) for t in range(25)])  # V rises by 21 % per step for every P ≻ 0
    P = lyapunov_P(A, fit_weight_lp(A, [(growing, np.ones(24, bool)), *rollouts], cfg=LPFitConfig(passes=6)))
    assert all(_monotone(P, z, k) for z, k in rollouts)
    assert not _monotone(P, growing, np.ones(24, bool))
