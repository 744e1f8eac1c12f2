"""M2: loss by hand, masks, labels, gauge degeneracy, batched == unbatched, converse initialisation."""

import copy

import numpy as np
import pytest
import torch

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.koopman.alpha import AlphaConfig
from arm_imitation.koopman.converse import least_squares_AB, lqr_gain
from arm_imitation.koopman.m2 import M2, M2Config


def _data(E=2, B=3, T=12, n_x=4, n_u=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    X = torch.randn(E, B, T, n_x, generator=g, dtype=torch.float64) * 0.5
    U = torch.randn(E, B, T, n_u, generator=g, dtype=torch.float64)
    return X, U


def _cfg(**kw):
    base = dict(
        n_models=2,
        n_x=4,
        n_u=2,
        n_z=7,
        hidden=(9,),
        seed=0,
        c1=2.0,
        c2=0.5,
        c3=0.3,
        c4=0.7,
        alpha=AlphaConfig(hidden=(5,)),
    )
    base.update(kw)
    return M2Config(**base)


def test_loss_terms_by_hand():
    m = M2(_cfg(alpha_rec=10.0))
    m.alpha.set_u_eq(torch.tensor([0.3, -0.2], dtype=torch.float64))
    X, U = _data()
    UL = U + 0.1
    t = {k: v.detach() for k, v in m.loss_terms(X, U=U, U_label=UL).items()}
    with torch.no_grad():
        A, B, K, Acl = (a[1] for a in m.matrices())
        Z, V, VL = m.encode(X)[1], m.alpha.inverse(X, U)[1], m.alpha.inverse(X, UL)[1]
        se = sum(float(((Z[b, s + 1] - A @ Z[b, s] - B @ V[b, s]) ** 2).sum()) for b in range(3) for s in range(11))
        dyn = sum(float(((Z[b, s + 1] - Acl @ Z[b, s]) ** 2).sum()) for b in range(3) for s in range(11))
        imit = float(((VL - Z @ K.T) ** 2).sum())
        re = float(((X[1] - m.decode(m.encode(X))[1]) ** 2).sum())
        uim = float(((UL[1] - m.policy(X)[1]) ** 2).sum())
    for key, ref in dict(se=se, sl_dyn=dyn, sl_imit=imit, re=re, u_imit=uim).items():
        assert float(t[key][1]) == pytest.approx(ref, rel=1e-12), key
    total = 2.0 * se + 0.5 * (dyn + imit) + 0.3 * 10.0 * re + 0.7 * uim
    assert float(t["total"][1]) == pytest.approx(total, rel=1e-12)


def test_gradients_finite_for_all_parameters_and_variants():
    X, U = _data()
    for alpha in (AlphaConfig(kind="linear"), AlphaConfig(hidden=(5,)), AlphaConfig(s_mode="free", s_max=None)):
        for gain in ("S", "K"):
            m = M2(_cfg(alpha=alpha, gain=gain, reduction="mean"))
            m.loss(X, U=U).backward()
            for name, p in m.named_parameters():
                assert p.grad is not None and torch.isfinite(p.grad).all(), name


def test_mask_padding_and_labels():
    m = M2(_cfg())
    X, U = _data()
    mask = torch.ones(X.shape[:-1], dtype=torch.bool)
    mask[0, 2, 7:] = False
    Xp, Up = X.clone(), U.clone()
    Xp[~mask], Up[~mask] = float("nan"), float("nan")
    full = m.loss_terms(Xp, mask, U=Up)
    cut = m.subset([0]).loss_terms(X[:1, 2:, :7], U=U[:1, 2:, :7])
    part = m.subset([0]).loss_terms(Xp[:1, 2:], mask[:1, 2:], U=Up[:1, 2:])
    for k in cut:
        assert torch.allclose(cut[k], part[k], rtol=1e-13), k
    assert all(torch.isfinite(v).all() for v in full.values())
    # labels only enter the imitation terms
    lab = m.loss_terms(X, U=U, U_label=U + 1.0)
    same = m.loss_terms(X, U=U)
    for k in ("se", "sl_dyn", "re"):
        assert torch.equal(lab[k], same[k])
    assert not torch.allclose(lab["sl_imit"], same["sl_imit"])
    with pytest.raises(DataShapeError, match="U must be"):
        m.loss(X)
    with pytest.raises(DataShapeError):
        m.loss(X, U=U[..., :1])


def _gauge(m, c):
    """(v, B, K, s) -> (c v, B / c, c K, s − log c) via the last-layer bias of ŝ (gain "K" model)."""
    g = copy.deepcopy(m)
    with torch.no_grad():
        g.B.mul_(1 / c)
        g.G.mul_(c)
        g.alpha.net.biases[-1][..., : m.config.n_u] -= np.log(c)
    return g


def test_scale_degeneracy_free_vs_normalized():
    """docs/method.md pitfall: with free s the gauge keeps J_SE', the J_SL dynamics term and the deployed
    torque, but shrinks the v-space imitation term by c²; normalised s (s(0) = 0) removes the gauge."""
    X, U = _data()
    c = 0.1
    free = M2(_cfg(gain="K", alpha=AlphaConfig(hidden=(5,), s_mode="free", s_max=None, anchored=False)))
    a, b = free.loss_terms(X, U=U), _gauge(free, c).loss_terms(X, U=U)
    for k in ("se", "sl_dyn", "re", "u_imit"):
        assert torch.allclose(a[k], b[k], rtol=1e-9), k
    assert torch.allclose(b["sl_imit"], c**2 * a["sl_imit"], rtol=1e-9)
    norm = M2(_cfg(gain="K", alpha=AlphaConfig(hidden=(5,), s_mode="normalized", s_max=None)))
    gauged = _gauge(norm, c)
    assert torch.allclose(gauged.alpha.scale_shift(X)[0], norm.alpha.scale_shift(X)[0], atol=1e-13)  # shift cancelled
    a, b = norm.loss_terms(X, U=U), gauged.loss_terms(X, U=U)
    assert not torch.allclose(b["se"], a["se"], rtol=1e-3)  # so B / c is no longer compensated


def test_batched_equals_unbatched_determinism_and_policy():
    cfg = _cfg(n_models=3, seed=(4, 5, 6))
    m, again = M2(cfg), M2(cfg)
    alone = M2(_cfg(n_models=1, seed=(5,)))
    for p, q, r in zip(m.parameters(), again.parameters(), alone.parameters()):
        assert torch.equal(p, q) and torch.equal(p[1:2], r)
    X, U = _data(E=3)
    m.loss(X, U=U).backward()
    alone.loss(X[1:2], U=U[1:2]).backward()
    for p, q in zip(m.parameters(), alone.parameters()):
        assert torch.allclose(p.grad[1:2], q.grad, rtol=1e-12, atol=1e-13)
    m.alpha.set_u_eq(torch.tensor([2.0, -1.0], dtype=torch.float64))
    assert torch.allclose(
        m.policy(torch.zeros(3, 1, 4, dtype=torch.float64)),
        torch.tensor([2.0, -1.0], dtype=torch.float64).expand(3, 1, 2),
        atol=1e-14,
    )
    z = m.encode(X[:, :, 0])
    K = m.matrices()[2]
    assert torch.allclose(m.step(z), m.step(z, z @ K.transpose(-1, -2)), atol=1e-12)
    sim = m.simulate(X[:, :, 0], 5)
    assert sim.shape == (3, 3, 5, 4) and torch.allclose(sim[:, :, 1], m.decode(m.step(z)), atol=1e-12)


def test_least_squares_then_converse_fits_a_linear_plant():
    """x⁺ = A x + B u with random inputs: LS (A, B) + LQR K + converse gives J_SE' ≈ 0, A + BK Schur."""
    rng = np.random.default_rng(0)
    A = 1.01 * np.eye(3) + 0.01 * (np.eye(3, k=1) + np.eye(3, k=-1))  # unstable (Dean et al.)
    Bp = rng.normal(size=(3, 2))
    X = np.zeros((1, 4, 30, 3))
    U = rng.normal(size=(1, 4, 30, 2))
    X[:, :, 0] = rng.normal(size=(4, 3))
    for t in range(29):
        X[:, :, t + 1] = X[:, :, t] @ A.T + U[:, :, t] @ Bp.T
    X, U = torch.from_numpy(X), torch.from_numpy(U)
    m = M2(
        M2Config(
            n_models=1, n_x=3, n_u=2, n_z=3, decoder="projection", alpha=AlphaConfig(kind="linear", use_u_eq=False)
        )
    )
    Ah, Bh = least_squares_AB(
        X[:, :, :-1].reshape(1, -1, 3), U[:, :, :-1].reshape(1, -1, 2), X[:, :, 1:].reshape(1, -1, 3)
    )
    m.set_matrices(Ah, Bh, lqr_gain(Ah, Bh))
    terms = {k: v.detach() for k, v in m.loss_terms(X, U=U).items()}
    assert float(terms["se"]) < 1e-18 * float((X**2).sum())
    A2, B2, K2, Acl = m.matrices()
    assert torch.allclose(A2[0], torch.from_numpy(A), atol=1e-10) and torch.allclose(
        B2[0], torch.from_numpy(Bp), atol=1e-10
    )
    assert torch.linalg.eigvals(Acl).abs().max() < 1


def test_config_validation():
    for bad in (dict(gain="P"), dict(reduction="max"), dict(n_u=0), dict(n_u=9), dict(c3=-1.0), dict(decoder="x")):
        with pytest.raises(ConfigError, match="valid|must"):
            _cfg(**bad)
    cfg = _cfg(alpha=dict(kind="linear"))
    assert isinstance(cfg.alpha, AlphaConfig) and cfg.alpha.kind == "linear"


def test_policy_fn_is_the_policy_with_K_computed_once():
    """Over a 3-step closed loop x <- x + 0.1 u(x), the function from policy_fn (K once) gives the same
    torques and the same parameter gradients as calling policy (K per call)."""
    X = _data(E=2, B=4, T=1)[0][:, :, 0]
    grads = []
    for once in (True, False):
        m = M2(_cfg())
        f = m.policy_fn() if once else m.policy
        x, total = X, 0.0
        for _ in range(3):
            u = f(x)
            total = total + (u**2).sum()
            x = x + 0.1 * torch.cat([u, u], -1)
        total.backward()
        grads.append([p.grad.clone() for p in m.parameters() if p.grad is not None])
    assert len(grads[0]) == len(grads[1]) > 0
    for a, b in zip(*grads):
        assert torch.allclose(a, b, rtol=1e-11, atol=1e-14)
