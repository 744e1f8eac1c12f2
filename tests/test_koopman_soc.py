"""SOC baseline: projections (orthogonal, PSD clip, invertible S), stability of A = S⁻¹OCS, the fit."""

import itertools
import json

import numpy as np
import pytest
import torch

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.koopman.models import KoopmanModel, make_model
from arm_imitation.koopman.soc import SOC, SOCConfig, project_invertible, project_orthogonal, project_psd, soc_matrix


def _rand(shape, seed, scale=1.0):
    g = torch.Generator().manual_seed(seed)
    return scale * torch.randn(shape, generator=g, dtype=torch.float64)


def test_polar_projection_is_orthogonal_and_nearest():
    eye = torch.eye(6, dtype=torch.float64)
    for seed, scale in itertools.product(range(4), (1e-3, 1.0, 1e3)):
        M = _rand((8, 6, 6), seed, scale)
        O = project_orthogonal(M)
        assert float((O.transpose(-1, -2) @ O - eye).abs().max()) < 1e-12
        others = project_orthogonal(_rand((8, 6, 6), seed + 100))  # random orthogonal competitors
        assert bool(((M - O).norm(dim=(-1, -2)) <= (M - others).norm(dim=(-1, -2)) + 1e-12).all())
        assert float((project_orthogonal(O) - O).abs().max()) < 1e-12  # idempotent


def test_eigen_clipping_gives_0_le_C_le_cmax():
    for seed, c_max in itertools.product(range(4), (1.0, 0.5)):
        C = project_psd(_rand((8, 5, 5), seed, 3.0), c_max)
        assert float((C - C.transpose(-1, -2)).abs().max()) < 1e-14
        w = torch.linalg.eigvalsh(C)
        assert float(w.min()) > -1e-12 and float(w.max()) < c_max + 1e-12
        np.testing.assert_allclose(project_psd(C, c_max).numpy(), C.numpy(), atol=1e-12)
    V = project_orthogonal(_rand((5, 5), 9))
    inside = V @ torch.diag(torch.tensor([0.0, 0.1, 0.5, 0.9, 1.0], dtype=torch.float64)) @ V.T
    np.testing.assert_allclose(project_psd(inside).numpy(), inside.numpy(), atol=1e-12)


def test_projected_parameters_give_stable_A_over_scales():
    for seed, scale in itertools.product(range(5), (1e-3, 1.0, 1e3)):
        S = project_invertible(_rand((16, 4, 4), seed, scale), 1e-6)
        s = torch.linalg.svdvals(S)
        assert float((s[:, -1] / s[:, 0]).min()) >= 1e-6 * (1 - 1e-9) and float((s[:, 0] - 1).abs().max()) < 1e-12
        A = soc_matrix(
            S, project_orthogonal(_rand((16, 4, 4), seed + 1, scale)), project_psd(_rand((16, 4, 4), seed + 2, scale))
        )
        assert float(torch.linalg.eigvals(A).abs().max()) <= 1 + 1e-9


def test_fit_on_random_data_is_stable_and_monotone():
    X = _rand((3, 4, 12, 3), 0, 2.0)  # pure noise: the least-squares A is far from stable-feasible
    X[0, 0, :3] = X[0, 0, :3] * 50.0
    model = SOC(SOCConfig(n_models=3, n_x=3, lifting="state", iters=300))
    hist = model.fit(X)
    assert all(b <= a + 1e-12 for a, b in zip(hist, hist[1:]))
    rho = torch.linalg.eigvals(model.A()).abs().amax(-1)
    assert float(rho.max()) <= 1 + 1e-9
    O, C = model.O, model.C
    assert float((O.transpose(-1, -2) @ O - torch.eye(3, dtype=torch.float64)).abs().max()) < 1e-12
    w = torch.linalg.eigvalsh(C)
    assert float(w.min()) > -1e-12 and float(w.max()) < 1 + 1e-12
    np.testing.assert_allclose(float(model.loss_terms(X)["pred"].mean()), hist[-1], rtol=1e-9)


def test_fit_recovers_a_feasible_system_and_fit_improves_an_infeasible_one():
    V = project_orthogonal(_rand((3, 3), 4))
    A_true = V @ torch.diag(torch.tensor([0.95, 0.5, 0.2], dtype=torch.float64)) @ V.T  # = O C with O = I
    x = _rand((5, 3), 3)
    traj = [x]
    for _ in range(15):
        traj.append(traj[-1] @ A_true.T)
    X = torch.stack(traj, 1)[None]
    model = make_model("soc", dict(n_models=1, n_x=3, lifting="state", ridge=0.0, iters=50))
    assert isinstance(model, SOC) and isinstance(model, KoopmanModel)
    model.fit(X)
    np.testing.assert_allclose(model.A()[0].numpy(), A_true.numpy(), atol=1e-8)
    np.testing.assert_allclose(model.simulate(X[:, :, 0], 16).numpy(), X.numpy(), atol=1e-7)
    R = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    A_rot = (
        0.9
        * torch.tensor([[0.8, -0.6, 0], [0.6, 0.8, 0], [0, 0, 1.0]], dtype=torch.float64)
        @ torch.diag(torch.tensor([1.0, 1.0, 0.5], dtype=torch.float64))
        @ R
    )  # non-normal product: polar init is not optimal
    traj = [x]
    for _ in range(15):
        traj.append(traj[-1] @ A_rot.T)
    X2 = torch.stack(traj, 1)[None]
    m2 = SOC(SOCConfig(n_models=1, n_x=3, lifting="state", iters=400))
    hist = m2.fit(X2)
    assert hist[-1] <= hist[0] and float(torch.linalg.eigvals(m2.A()).abs().max()) <= 1 + 1e-9


def test_poly_lifting_features_and_interface():
    cfg = SOCConfig(n_models=2, n_x=2, lifting="poly", degree=3, iters=200)
    assert cfg.n_z == 2 + 3 + 4
    model = SOC(cfg)
    x = torch.tensor([[[2.0, 3.0]], [[0.0, 0.0]]], dtype=torch.float64)
    z = model.encode(x)
    np.testing.assert_array_equal(z[0, 0].numpy(), [2, 3, 4, 6, 9, 8, 12, 18, 27])
    assert float(z[1].abs().max()) == 0.0 and torch.equal(model.decode(z), x)
    X = _rand((2, 3, 8, 2), 7, 0.5)
    mask = torch.ones(2, 3, 8, dtype=torch.bool)
    mask[1, 0, 5:] = False
    hist = model.fit(X, mask)
    assert float(torch.linalg.eigvals(model.A()).abs().max()) <= 1 + 1e-9 and np.isfinite(hist[-1])
    assert model.simulate(X[:, :, 0], 6).shape == (2, 3, 6, 2) and model.step(z).shape == z.shape
    sub = model.subset([1])
    assert sub.n_models == 1 and torch.equal(sub.C[0], model.C[1])
    np.testing.assert_allclose(sub.A()[0].numpy(), model.A()[1].numpy(), rtol=1e-12, atol=1e-12)
    cert = model.certificate()
    json.loads(json.dumps(cert))
    assert cert["max_spectral_radius"] <= 1 + 1e-9
    with pytest.raises(DataShapeError):
        model.step(z, z)
    with pytest.raises(DataShapeError):
        model.subset([2])


def test_config_errors_list_choices():
    with pytest.raises(ConfigError, match="valid"):
        SOCConfig(n_models=1, n_x=2, lifting="rbf")
    with pytest.raises(ConfigError):
        SOCConfig(n_models=1, n_x=2, lifting="poly", degree=1)
    with pytest.raises(ConfigError):
        SOCConfig(n_models=1, n_x=2, c_max=1.5)
