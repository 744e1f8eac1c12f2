"""The fitted Lyapunov weight Q: the Gram operator, the certificate it gives, and what it buys."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from train_fixtures import tiny_settings

from arm_imitation.errors import ConfigError, DataShapeError, StabilityError
from arm_imitation.koopman.converse import lyapunov_P
from arm_imitation.koopman.lyapunov_weight import WeightFitConfig, doubling_passes, fit_weight, lyapunov_sum
from arm_imitation.koopman.m2 import M2, M2Config
from arm_imitation.learn.metrics import certificate_json, certificate_problems


def _schur(rng, N, rho):
    A = rng.normal(size=(N, N))
    return A * rho / np.abs(np.linalg.eigvals(A)).max()


@pytest.mark.parametrize("seed", range(12))
def test_the_doubling_sum_is_the_lyapunov_solution_with_any_thread_count(seed):
    rng = np.random.default_rng(seed)
    N, rho, scale = int(rng.integers(2, 7)), rng.uniform(0.1, 0.999), 10.0 ** rng.uniform(-3, 3)
    A = _schur(rng, N, rho)
    M = rng.normal(size=(N, N))
    Q = scale * (M @ M.T + 0.1 * np.eye(N))
    passes = doubling_passes(A)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        P = lyapunov_sum(torch.from_numpy(A), torch.from_numpy(Q), passes).numpy()
        torch.set_num_threads(2)
        again = lyapunov_sum(torch.from_numpy(A), torch.from_numpy(Q), passes).numpy()
    finally:
        torch.set_num_threads(threads)
    np.testing.assert_allclose(P, lyapunov_P(A, Q), rtol=1e-7, atol=1e-10 * np.abs(P).max())
    np.testing.assert_allclose(P - A.T @ P @ A, Q, rtol=1e-7, atol=1e-9 * np.abs(P).max())
    np.testing.assert_array_equal(again, P)  # the same bits with one thread and with two


def _shear_plant(rng, N=4, n=600):
    """The model steps z -> 0.9 z; the 'plant' steps z -> 0.9 S z with a shear S (‖0.9 S‖ > 1, ρ = 0.9):
    V = |z|² (Q = I) rises on part of the states, while P − A_CLᵀPA_CL = Q for some Q makes V fall on all."""
    A = 0.9 * np.eye(N)
    S = np.eye(N) + 0.6 * np.eye(N, k=1)
    z0 = rng.normal(size=(n, N))
    return A, z0, z0 @ (0.9 * S).T


def _fraction(P, z0, z1):
    return float(np.mean(np.einsum("bi,ij,bj->b", z1, P, z1) < np.einsum("bi,ij,bj->b", z0, P, z0)))


@pytest.mark.parametrize("seed", range(4))
def test_a_fitted_weight_is_a_strict_certificate_and_lowers_v_where_the_identity_does_not(seed):
    rng = np.random.default_rng(seed)
    A, z0, z1 = _shear_plant(rng)
    cfg = WeightFitConfig(eps=1e-3, iters=600)
    Q = fit_weight(A, [(z0, z1)], cfg)
    N = len(A)
    assert np.allclose(Q, Q.T) and np.trace(Q) == pytest.approx(1.0)
    assert np.linalg.eigvalsh(Q)[0] >= cfg.eps / N * (1 - 1e-9)
    P = lyapunov_P(A, Q)
    np.testing.assert_allclose(P - A.T @ P @ A, Q, atol=1e-12)
    held_out = _shear_plant(np.random.default_rng(100 + seed))
    assert _fraction(np.eye(N), *held_out[1:]) < 0.9
    assert _fraction(P, *held_out[1:]) > 0.99


def test_each_set_of_steps_weighs_the_same_whatever_its_size():
    rng = np.random.default_rng(5)
    A, z0, z1 = _shear_plant(rng, n=200)
    w0, w1 = rng.normal(size=(50, 4)), rng.normal(size=(50, 4)) * 0.8
    cfg = WeightFitConfig(iters=50)
    Q = fit_weight(A, [(z0, z1), (w0, w1)], cfg)
    tripled = fit_weight(A, [(z0, z1), (np.tile(w0, (3, 1)), np.tile(w1, (3, 1)))], cfg)
    np.testing.assert_allclose(tripled, Q, rtol=1e-9, atol=1e-12)
    merged = fit_weight(A, [(np.concatenate([z0, w0]), np.concatenate([z1, w1]))], cfg)
    assert not np.allclose(merged, Q)  # one set of 250 steps weighs its rows alike instead


def test_fit_weight_refuses_bad_input():
    A, z0, z1 = _shear_plant(np.random.default_rng(0))
    with pytest.raises(DataShapeError):
        fit_weight(A, [(z0, z1[:, :3])])
    with pytest.raises(StabilityError, match="Schur"):
        fit_weight(1.2 * np.eye(4), [(z0, z1)])
    with pytest.raises(ConfigError):
        WeightFitConfig(eps=0.0)
    z1 = z1.copy()
    z1[0] = np.nan  # a failed step is left out
    assert np.all(np.isfinite(fit_weight(A, [(z0, z1)], WeightFitConfig(iters=5))))


def _m2(lyapunov):
    return M2(M2Config(n_models=1, n_x=2, n_u=1, n_z=5, hidden=(6,), seed=3, lyapunov=lyapunov))


def test_the_certificate_carries_the_fitted_weight_and_refuses_an_edited_one():
    plain = certificate_json(_m2("identity"))
    assert "Q" not in plain and plain["lyapunov_equation"].endswith("= I")
    model = _m2("fitted")
    assert torch.equal(model.lyapunov_weight()[0], torch.eye(5, dtype=torch.float64))
    M = np.random.default_rng(0).normal(size=(5, 5))
    Q = M @ M.T + 0.01 * np.eye(5)
    model.set_lyapunov_weight(torch.from_numpy(Q)[None])
    cert = json.loads(json.dumps(certificate_json(model)))
    A_cl, P = np.asarray(cert["A_CL"]), np.asarray(cert["P"])
    assert cert["certified"] and cert["lyapunov_equation"].endswith("= Q")
    np.testing.assert_allclose(P - A_cl.T @ P @ A_cl, Q, atol=1e-9)
    assert certificate_problems(cert, model) == []
    edited = dict(cert, Q=(2 * Q).tolist())
    assert any(p.startswith("Q differs") for p in certificate_problems(edited, model))
    assert any("= Q" in p for p in certificate_problems(edited, model))
    with pytest.raises(ConfigError, match="identity Lyapunov weight"):
        _m2("identity").set_lyapunov_weight(torch.from_numpy(Q)[None])


def test_training_fits_the_weight_on_the_arm_and_leaves_the_torque_alone(tmp_path):
    from arm_imitation.learn.deploy import load_policy
    from arm_imitation.learn.training import train

    runs = {}
    kinds = {"identity": {"lyapunov_q": "identity"}, "plant": {"lyapunov_q": "plant"}}
    kinds["lp"] = {"lyapunov_q": "plant", "lyapunov_solver": "lp", "lyapunov_pushes": 1}
    for name, opts in kinds.items():
        s = tiny_settings(tmp_path / name, max_iters=10, rounds=0, val_demo=-1, val_every=5, lyapunov_starts=2, **opts)
        code, m = train(s)
        assert code == 0
        runs[name] = (load_policy(tmp_path / name), m)
    plain = runs["identity"][0]
    q = np.random.default_rng(0).uniform(-1, 1, (16, 2)) + np.asarray(plain.config["plant"]["q_goal"])
    qd = np.random.default_rng(1).normal(size=(16, 2))
    for name in ("plant", "lp"):
        fitted, fit = runs[name][0], runs[name][1]["lyapunov_fit"]
        for steps in ("tube", "rollouts"):
            assert fit[steps]["steps"] > 100 and fit[steps]["decrease"] >= fit[steps]["decrease_identity"]
        assert 0 <= fit["rollouts"]["monotone"] <= 1
        assert fit["Q_min_eig"] >= 1e-4 / fitted.P.shape[0] * (1 - 1e-9)
        np.testing.assert_array_equal(fitted.act(q, qd), plain.act(q, qd))
        assert not np.allclose(fitted.P, plain.P)
    assert runs["plant"][1]["lyapunov_fit"]["solver"] == "adam"
    assert runs["lp"][1]["lyapunov_fit"]["solver"] in ("adam", "lp")
    assert runs["lp"][1]["lyapunov_fit"]["rollouts"]["steps"] > runs["plant"][1]["lyapunov_fit"]["rollouts"]["steps"]
    assert runs["identity"][1]["lyapunov_fit"] is None


def test_the_weight_fit_options_are_checked():
    with pytest.raises(ConfigError, match="lyapunov_pushes >= 0"):
        tiny_settings(Path("unused"), lyapunov_pushes=-1)
    with pytest.raises(ConfigError, match=r"\['adam', 'lp'\]"):
        tiny_settings(Path("unused"), lyapunov_solver="simplex")
