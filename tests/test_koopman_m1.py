"""M1 (SKEL): exact rollouts, φ(0) = 0, masks, batched == unbatched, determinism, recovery of a
system with a known finite Koopman embedding."""

import numpy as np
import pytest
import torch

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.koopman.m1 import M1, M1Config
from arm_imitation.koopman.rollout import power_rollout


def _data(E, B, T, n_x, seed=0, scale=0.5):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(E, B, T, n_x, dtype=torch.float64, generator=g) * scale


@pytest.mark.parametrize("T", [1, 2, 3, 5, 8, 9, 31, 200])
def test_power_rollout_matches_sequential(T):
    g = torch.Generator().manual_seed(T)
    A = torch.randn(3, 6, 6, dtype=torch.float64, generator=g) * 0.4
    z0 = torch.randn(3, 2, 4, 6, dtype=torch.float64, generator=g)
    ref = [z0]
    for _ in range(T - 1):
        ref.append(torch.einsum("eij,eabj->eabi", A, ref[-1]))
    ref = torch.stack(ref, -2)
    Z = power_rollout(A, z0, T)
    assert Z.shape == (3, 2, 4, T, 6)
    assert torch.allclose(Z, ref, rtol=1e-12, atol=1e-12 * ref.abs().max().item())


@pytest.mark.parametrize("decoder", ["learned", "projection"])
def test_phi_zero_and_decoder_anchor(decoder):
    m = M1(M1Config(n_models=4, n_x=3, n_z=9, decoder=decoder, seed=3))
    z = m.encode(torch.zeros(4, 5, 3, dtype=torch.float64))
    assert z.shape == (4, 5, 9) and z.abs().max() < 1e-15  # exact up to GEMM rounding
    assert m.decode(torch.zeros(4, 2, 9, dtype=torch.float64)).abs().max() < 1e-15
    x = _data(4, 2, 7, 3)
    assert torch.equal(m.encode(x)[..., :3], x)  # φ contains x


def test_spectral_radius_below_one_at_init():
    for seed in range(20):
        m = M1(M1Config(n_models=3, n_x=2, n_z=10, seed=seed))
        assert torch.linalg.eigvals(m.A()).abs().max() < 1


def test_simulate_matches_stepping_and_shapes():
    m = M1(M1Config(n_models=2, n_x=2, n_z=6, hidden=(8,), seed=0))
    x0 = _data(2, 3, 1, 2)[:, :, 0]
    sim = m.simulate(x0, 12)
    assert sim.shape == (2, 3, 12, 2)
    z = m.encode(x0)
    for t in range(12):
        assert torch.allclose(sim[:, :, t], m.decode(z), atol=1e-12)
        z = m.step(z)


def test_loss_gradients_finite_and_padding_ignored():
    m = M1(M1Config(n_models=3, n_x=4, seed=1))
    X = _data(3, 4, 40, 4)
    mask = torch.ones(3, 4, 40, dtype=torch.bool)
    mask[0, 1, 25:] = False
    mask[2, 3, :] = False  # an empty trajectory contributes 0
    Xpad = X.clone()
    Xpad[~mask] = float("nan")
    loss = m.loss(Xpad, mask)
    loss.backward()
    assert torch.isfinite(loss)
    assert all(torch.isfinite(p.grad).all() for p in m.parameters())
    # the ragged trajectory equals a model fed only its valid prefix
    single = m.subset([0])
    ref = single.loss_terms(X[0:1, 1:2, :25])["total"]
    full = single.loss_terms(Xpad[0:1, 1:2], mask[0:1, 1:2])["total"]
    assert torch.allclose(ref, full, rtol=1e-13)
    assert m.loss_terms(Xpad, mask)["se"].shape == (3,)


def test_loss_is_eq13_by_hand():
    m = M1(M1Config(n_models=1, n_x=2, n_z=5, hidden=(7,), seed=4, alpha_rec=10.0))
    X = _data(1, 2, 6, 2)
    A, Z = m.A()[0].detach(), m.encode(X)[0].detach()
    total = 0.0
    for b in range(2):
        se = np.mean(
            [float(((Z[b, t].detach() - torch.linalg.matrix_power(A, t) @ Z[b, 0]) ** 2).sum()) for t in range(6)]
        )
        re = float(((X[0, b] - m.decode(Z[None]).detach()[0, b]) ** 2).sum(-1).mean())
        total += se + 10.0 * re
    assert float(m.loss(X).detach()) == pytest.approx(total, rel=1e-12)


def test_batched_equals_unbatched_and_determinism():
    cfg = M1Config(n_models=3, n_x=2, n_z=6, hidden=(8, 8), seed=(11, 12, 13))
    m = M1(cfg)
    alone = M1(M1Config(n_models=1, n_x=2, n_z=6, hidden=(8, 8), seed=(12,)))
    again = M1(cfg)
    for p, q in zip(m.parameters(), again.parameters()):
        assert torch.equal(p, q)
    for p, q in zip(m.parameters(), alone.parameters()):
        assert torch.equal(p[1:2], q)
    X = _data(3, 4, 10, 2)
    m.loss(X).backward()
    alone.loss(X[1:2]).backward()
    for p, q in zip(m.parameters(), alone.parameters()):
        assert torch.allclose(p.grad[1:2], q.grad, rtol=1e-12, atol=1e-14)
    assert torch.allclose(m.simulate(X[:, :, 0], 9)[1:2], alone.simulate(X[1:2, :, 0], 9), atol=1e-13)


def test_bad_inputs_raise_typed_errors():
    with pytest.raises(ConfigError, match="valid"):
        M1Config(n_models=1, n_x=2, decoder="magic")
    with pytest.raises(ConfigError):
        M1Config(n_models=1, n_x=4, n_z=3)
    with pytest.raises(ConfigError):
        M1Config(n_models=2, n_x=2, seed=(1, 2, 3))
    m = M1(M1Config(n_models=2, n_x=2, n_z=4, hidden=(4,)))
    with pytest.raises(DataShapeError):
        m.loss(_data(3, 1, 5, 2))
    with pytest.raises(DataShapeError):
        m.loss(_data(2, 1, 5, 2).float())
    bad = torch.ones(2, 1, 5, dtype=torch.bool)
    bad[0, 0, 0] = False
    with pytest.raises(DataShapeError, match="first sample"):
        m.loss(_data(2, 1, 5, 2), bad)


def _known_system(B=32, T=25, a=0.7, b=0.95, c=1.0, seed=0):
    """x1+ = a x1, x2+ = b x2 + c x1²: [x1, x2, x1²] is an exact Koopman lifting with eig {a, b, a²}."""
    g = torch.Generator().manual_seed(seed)
    traj = [torch.empty(B, 2, dtype=torch.float64).uniform_(-1, 1, generator=g)]
    for _ in range(T - 1):
        x1, x2 = traj[-1][:, 0], traj[-1][:, 1]
        traj.append(torch.stack([a * x1, b * x2 + c * x1**2], -1))
    return torch.stack(traj, 1)[None]


def test_recovers_known_koopman_embedding():
    """N = 3 with a 16-unit tanh φ_NN: after 1000 Adam steps, two independent seeds (one batch)
    predict 24 steps ahead to RMS < 0.01 and eig(A) within 0.015 of {0.49, 0.7, 0.95}.

    Tolerance: tanh units only approximate x1² on [-1, 1]; the residual multi-step lifted error
    (mean SE ~1e-3) perturbs the eigenvalues by O(1e-3..1e-2) (measured max 0.01, seeds 1-2).
    """
    torch.manual_seed(0)
    X = _known_system().expand(2, -1, -1, -1).contiguous()
    m = M1(M1Config(n_models=2, n_x=2, n_z=3, hidden=(16,), activation="tanh", decoder="projection", seed=1))
    opt = torch.optim.Adam(m.parameters(), lr=1e-2)
    first = None
    for _ in range(1000):
        opt.zero_grad()
        loss = m.loss(X)
        first = first if first is not None else float(loss.detach())
        loss.backward()
        opt.step()
    with torch.no_grad():
        assert float(m.loss(X)) < 1e-3 * first
        rms = ((m.simulate(X[:, :, 0], X.shape[2]) - X) ** 2).mean(dim=(1, 2, 3)).sqrt()
        assert (rms < 0.01).all(), rms
        one_step = m.decode(m.step(m.encode(X[:, :, :-1]))) - X[:, :, 1:]
        assert (one_step**2).mean().sqrt() < 0.01 and one_step.abs().max() < 0.05
        eig = torch.linalg.eigvals(m.A())
        assert eig.imag.abs().max() < 1e-6
        found = np.sort(eig.real.numpy(), axis=-1)
        assert np.abs(found - np.array([0.49, 0.7, 0.95])).max() < 0.015, found
