"""LKIS baseline: least-squares Koopman matrix, loss terms, exact recovery, training, interface."""

import json

import numpy as np
import pytest
import torch

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.koopman.lkis import LKIS, LKISConfig, LKISTrainConfig, train_lkis, weighted_pairs
from arm_imitation.koopman.models import KoopmanModel, make_model


def _ragged(E=2, B=3, T=7, n=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    X = torch.randn(E, B, T, n, generator=g, dtype=torch.float64)
    mask = torch.ones(E, B, T, dtype=torch.bool)
    mask[0, 1, 4:] = False
    mask[1, 2, 2:] = False
    X[~mask] = float("nan")  # padding may hold NaN
    return X, mask


def test_least_squares_K_matches_numpy_lstsq():
    X, _ = _ragged()
    model = LKIS(LKISConfig(n_models=2, n_x=2, n_z=5, hidden=(6,), ridge=0.0, seed=3))
    mask = torch.ones(X.shape[:3], dtype=torch.bool)
    X = torch.nan_to_num(X)
    with torch.no_grad():
        Z = model.encode(X)
        K = model.koopman_matrix(Z, mask)
    for e in range(2):
        z = Z[e].numpy()
        Z0, Z1 = z[:, :-1].reshape(-1, 5), z[:, 1:].reshape(-1, 5)
        K_np = np.linalg.lstsq(Z0, Z1, rcond=None)[0].T  # Z1 ≈ Z0 Kᵀ, i.e. K = Y1 Y0⁺
        np.testing.assert_allclose(K[e].numpy(), K_np, atol=1e-10, rtol=1e-8)


def test_ragged_weighted_least_squares_is_the_minimiser_of_pred():
    X, mask = _ragged(seed=1)
    model = LKIS(LKISConfig(n_models=2, n_x=2, n_z=4, hidden=(5,), ridge=0.0, seed=0))
    with torch.no_grad():
        Xc = torch.where(mask.unsqueeze(-1), X, torch.zeros(()))
        Z = model.encode(Xc)
        K = model.koopman_matrix(Z, mask)
        pair = mask[:, :, 1:] & mask[:, :, :-1]

        def pred(Km):
            err = ((Z[:, :, 1:] - Z[:, :, :-1] @ Km.transpose(-1, -2)[:, None]) ** 2).sum(-1)
            return (torch.where(pair, err, torch.zeros(())).sum(-1) / pair.sum(-1)).sum(-1)

        base = pred(K)
        np.testing.assert_allclose(base.numpy(), model.loss_terms(X, mask)["pred"].numpy(), rtol=1e-10)
        g = torch.Generator().manual_seed(5)
        for _ in range(20):  # every perturbation increases the prediction error (K is the argmin)
            assert bool((pred(K + 1e-3 * torch.randn(K.shape, generator=g, dtype=torch.float64)) > base).all())
        Z0, Z1 = weighted_pairs(Z, mask)
        assert Z0.shape == (2, 3 * 6, 4) and bool((Z0[0].reshape(3, 6, 4)[1, 3:] == 0).all())


def test_exact_recovery_of_a_linear_system_and_simulation():
    A = torch.tensor([[0.9, 0.2], [-0.1, 0.8]], dtype=torch.float64)
    x0 = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.5, -0.3]], dtype=torch.float64)
    traj = [x0]
    for _ in range(9):
        traj.append(traj[-1] @ A.T)
    X = torch.stack(traj, 1)[None]  # (1, 3, 10, 2)
    model = LKIS(LKISConfig(n_models=1, n_x=2, n_z=2, decoder="projection", ridge=0.0))  # φ = identity
    K = model.freeze(X)
    np.testing.assert_allclose(K[0].numpy(), A.numpy(), atol=1e-12)
    np.testing.assert_allclose(model.simulate(X[:, :, 0], 10).numpy(), X.numpy(), atol=1e-10)
    terms = model.loss_terms(X)
    assert float(terms["pred"]) < 1e-24 and float(terms["re"]) == 0.0


def test_interface_freeze_subset_and_batching():
    X, mask = _ragged(E=3, seed=2)
    cfg = dict(n_models=3, n_x=2, n_z=4, hidden=(5,), seed=(7, 8, 9))
    model = make_model("lkis", cfg)
    assert isinstance(model, LKIS) and isinstance(model, KoopmanModel)
    with pytest.raises(ConfigError, match="freeze"):
        model.A()
    model.freeze(X, mask)
    assert model.simulate(torch.zeros(3, 2, 2, dtype=torch.float64), 5).shape == (3, 2, 5, 2)
    assert model.step(model.encode(X[:, :1, :1].nan_to_num())).shape == (3, 1, 1, 4)
    with pytest.raises(DataShapeError):
        model.step(torch.zeros(3, 1, 4, dtype=torch.float64), torch.zeros(3, 1, 1, dtype=torch.float64))
    with pytest.raises(DataShapeError):
        model.loss(X, mask, U=X)
    one = LKIS(LKISConfig(n_models=1, n_x=2, n_z=4, hidden=(5,), seed=(8,)))
    single = one.loss_terms(X[1:2], mask[1:2])["total"]
    np.testing.assert_allclose(
        model.loss_terms(X, mask)["total"][1:2].detach().numpy(), single.detach().numpy(), rtol=1e-12
    )
    sub = model.subset([2])
    assert sub.n_models == 1 and torch.equal(sub.A()[0], model.A()[2]) and sub.config.seed == (9,)
    cert = model.certificate()
    json.loads(json.dumps(cert))
    rho = np.abs(np.linalg.eigvals(model.A().numpy())).max(-1)
    assert cert["max_spectral_radius"] == pytest.approx(rho.max())
    assert all(r["certified"] == (r["spectral_radius"] < 1) for r in cert["models"])


def test_training_reduces_loss_and_freezes_on_training_data():
    t = torch.linspace(0, 3, 16, dtype=torch.float64)
    x0 = torch.tensor([[1.0, 0.0], [0.0, -1.0]], dtype=torch.float64)
    X = torch.stack([x0[:, :1] * torch.exp(-t) * torch.cos(2 * t), x0[:, 1:] * torch.exp(-t) + 0 * t], -1)
    X = X.expand(2, *X.shape).contiguous()  # (2, 2, 16, 2)
    model = LKIS(LKISConfig(n_models=2, n_x=2, n_z=5, hidden=(8,), seed=0, alpha_rec=1.0))
    hist = train_lkis(model, X, None, LKISTrainConfig(epochs=60, lr=1e-2))
    assert len(hist) == 60 and hist[-1] < hist[0]
    assert all(np.isfinite(hist)) and bool(model.frozen.all())
    with torch.no_grad():
        np.testing.assert_allclose(
            model.A().numpy(), model.koopman_matrix(model.encode(X), torch.ones(2, 2, 16, dtype=torch.bool)).numpy()
        )
    for p in model.parameters():
        assert p.grad is None or bool(torch.isfinite(p.grad).all())


def test_config_errors_list_choices():
    with pytest.raises(ConfigError, match="valid"):
        LKISConfig(n_models=1, n_x=2, decoder="mlp")
    with pytest.raises(ConfigError, match="valid"):
        LKISConfig(n_models=1, n_x=2, activation="gelu")
    with pytest.raises(ConfigError):
        LKISConfig(n_models=1, n_x=3, n_z=2)
    with pytest.raises(ConfigError):
        LKISConfig(n_models=2, n_x=2, seed=(1,))
    with pytest.raises(ConfigError):
        LKISTrainConfig(epochs=0)
