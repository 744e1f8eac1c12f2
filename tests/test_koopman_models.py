"""Model registry, common interface and stability certificates (random and trained models)."""

import json

import numpy as np
import pytest
import torch

from arm_imitation.errors import ConfigError
from arm_imitation.koopman.alpha import AlphaConfig
from arm_imitation.koopman.certificate import certificate, lyapunov_record
from arm_imitation.koopman.m1 import M1, M1Config
from arm_imitation.koopman.m2 import M2, M2Config
from arm_imitation.koopman.models import MODELS, KoopmanModel, config_class, make_model


def test_make_model_by_name():
    m1 = make_model("m1", dict(n_models=2, n_x=3, n_z=5, hidden=(4,)))
    m2 = make_model("m2", M2Config(n_models=2, n_x=3, n_u=1, n_z=5, hidden=(4,)))
    assert isinstance(m1, M1) and isinstance(m2, M2)
    assert isinstance(m1, KoopmanModel) and isinstance(m2, KoopmanModel)
    assert config_class("m2") is M2Config and sorted(MODELS) == ["lkis", "m1", "m2", "soc"]
    with pytest.raises(ConfigError, match=r"valid: \['lkis', 'm1', 'm2', 'soc'\]"):
        make_model("m3", {})
    with pytest.raises(ConfigError, match="M1Config"):
        make_model("m1", M2Config(n_models=1, n_x=3, n_u=1, n_z=5))


def test_common_interface_shapes():
    X = torch.randn(2, 3, 6, 3, dtype=torch.float64)
    U = torch.randn(2, 3, 6, 1, dtype=torch.float64)
    for name, kw in (("m1", {}), ("m2", dict(n_u=1))):
        m = make_model(name, dict(n_models=2, n_x=3, n_z=5, hidden=(4,), **kw))
        z = m.encode(X)
        assert z.shape == (2, 3, 6, 5) and m.decode(z).shape == X.shape and m.step(z).shape == z.shape
        assert m.simulate(X[:, :, 0], 4).shape == (2, 3, 4, 3)
        loss = m.loss(X, U=U) if name == "m2" else m.loss(X)
        assert loss.dim() == 0 and torch.isfinite(loss)
        assert m.subset([1]).n_models == 1


def _scaled_params(m, seed):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name in ("L", "R", "B", "G"):
            if hasattr(m, name):
                p = getattr(m, name)
                sc = 10 ** (torch.rand(p.shape[0], 1, 1, generator=g, dtype=torch.float64) * 6 - 3)
                p.copy_(torch.randn(p.shape, generator=g, dtype=torch.float64) * sc)


def _check(cert, E):
    json.loads(json.dumps(cert))  # JSON-serialisable
    assert cert["n_models"] == E and len(cert["models"]) == E
    for r in cert["models"]:
        assert r["spectral_radius"] < 1 and r["P_min_eig"] > 0 and r["decrease_min_eig"] > 0 and r["certified"]
        P, A = np.array(r["P"]), np.array(r.get("A_CL", r["A"]))
        assert np.all(np.linalg.eigvalsh(P - A.T @ P @ A) > 0)


def test_certificate_random_models_over_scales():
    for seed in range(3):
        m1 = M1(M1Config(n_models=8, n_x=2, n_z=6, hidden=(4,), seed=seed))
        _scaled_params(m1, seed)
        _check(m1.certificate(), 8)
        m2 = M2(M2Config(n_models=8, n_x=2, n_u=2, n_z=6, hidden=(4,), seed=seed))
        _scaled_params(m2, seed + 10)
        cert = m2.certificate()
        _check(cert, 8)
        assert all(r["gain_residual_relative"] < 1e-12 for r in cert["models"])
        assert {"A", "B", "K", "A_CL", "spectral_radius_open_loop"} <= set(cert["models"][0])


def test_certificate_trained_models():
    g = torch.Generator().manual_seed(0)
    X = torch.randn(2, 4, 15, 3, generator=g, dtype=torch.float64).cumsum(2) * 0.1
    U = torch.randn(2, 4, 15, 1, generator=g, dtype=torch.float64)
    models = [
        M1(M1Config(n_models=2, n_x=3, n_z=6, hidden=(8,))),
        M2(M2Config(n_models=2, n_x=3, n_u=1, n_z=6, hidden=(8,), alpha=AlphaConfig(hidden=(4,)))),
    ]
    for m in models:
        opt = torch.optim.Adam(m.parameters(), lr=1e-2)
        first = None
        for _ in range(60):
            opt.zero_grad()
            loss = m.loss(X, U=U) if m.name == "m2" else m.loss(X)
            first = float(loss.detach()) if first is None else first
            loss.backward()
            opt.step()
        assert float(loss.detach()) < first
        cert = m.certificate()
        _check(cert, 2)
        assert cert["all_certified"] and cert["max_spectral_radius"] < 1


def test_certificate_reports_failure_instead_of_raising():
    rec = lyapunov_record(np.diag([1.2, 0.5]))
    assert rec["certified"] is False and rec["spectral_radius"] == pytest.approx(1.2)
    with pytest.raises(ConfigError, match="valid"):
        certificate(torch.nn.Linear(2, 2))
