"""Pre-feedback maps α and the embedding φ: exact inverses, anchoring, bounds, Jacobians."""

import itertools

import pytest
import torch

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.koopman.alpha import Alpha, AlphaConfig
from arm_imitation.koopman.embedding import Embedding, LearnedDecoder, ProjectionDecoder, make_decoder
from arm_imitation.koopman.nets import make_generators

VARIANTS = [dict(kind="linear", use_u_eq=False), dict(kind="linear", use_u_eq=True)] + [
    dict(kind="coupling", anchored=a, s_mode=s, s_max=b)
    for a, s, b in itertools.product([True, False], ["normalized", "free"], [2.0, None])
]


def _alpha(variant, E=3, n_x=4, n_u=2, seed=0):
    a = Alpha(AlphaConfig(**variant), E, n_x, n_u, make_generators(range(seed, seed + E)))
    a.set_u_eq(torch.tensor([[1.5, -3.0], [0.2, 0.0], [10.0, 4.0]], dtype=torch.float64)[:E])
    return a


@pytest.mark.parametrize("variant", VARIANTS, ids=str)
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_inverse_round_trip(variant, scale):
    a = _alpha(variant)
    g = torch.Generator().manual_seed(int(scale * 1000) % 97)
    x = torch.randn(3, 5, 7, 4, generator=g, dtype=torch.float64) * scale
    v = torch.randn(3, 5, 7, 2, generator=g, dtype=torch.float64) * scale
    u = a(x, v)
    assert u.shape == v.shape
    assert torch.allclose(a.inverse(x, u), v, rtol=1e-12, atol=1e-12 * scale)
    assert torch.allclose(a(x, a.inverse(x, u)), u, rtol=1e-12, atol=1e-12 * max(scale, 10.0))


@pytest.mark.parametrize("variant", VARIANTS, ids=str)
def test_goal_torque_and_bounds(variant):
    a = _alpha(variant)
    x0 = torch.zeros(3, 1, 4, dtype=torch.float64)
    v0 = torch.zeros(3, 1, 2, dtype=torch.float64)
    u0 = a(x0, v0)[:, 0]
    cfg = a.config
    if cfg.kind == "linear" and not cfg.use_u_eq:
        assert torch.equal(u0, torch.zeros_like(u0))
    elif cfg.kind == "linear" or cfg.anchored:
        assert torch.allclose(u0, a.u_eq, atol=1e-14)  # the goal torque is exactly u_eq
    x = torch.randn(3, 200, 4, dtype=torch.float64) * 100
    s, _ = a.scale_shift(x)
    if cfg.kind == "coupling" and cfg.s_max is not None:
        assert s.abs().max() <= cfg.s_max
    if cfg.kind == "coupling" and cfg.s_mode == "normalized":
        assert a.scale_shift(x0)[0].abs().max() < 1e-15  # s(0) = 0: no room for the scale gauge


@pytest.mark.parametrize("variant", VARIANTS, ids=str)
def test_anchor_follows_u_eq(variant):
    """w_eq is recomputed whenever u_eq changed (set_u_eq, a loaded state dict), else reused."""
    a, b = _alpha(variant), _alpha(variant, seed=5)
    first = a.w_eq()
    assert a.w_eq() is first
    a.set_u_eq(torch.tensor([0.7, 2.0], dtype=torch.float64))
    assert torch.equal(a.w_eq(), a.stage.anchor(a.u_eq, torch)) and not torch.equal(a.w_eq(), first)
    b.set_u_eq(torch.tensor([-1.0, 0.5], dtype=torch.float64))
    a.load_state_dict(b.state_dict())
    assert torch.equal(a.w_eq(), b.w_eq())


def test_alpha_jacobians_match_finite_differences():
    a = _alpha(dict(kind="coupling"), E=2)
    g = torch.Generator().manual_seed(5)
    x = torch.randn(2, 3, 4, generator=g, dtype=torch.float64, requires_grad=True)
    v = torch.randn(2, 3, 2, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(a, (x, v))
    assert torch.autograd.gradcheck(a.inverse, (x, v))
    u = a(x, v).sum()
    u.backward()
    assert all(torch.isfinite(p.grad).all() for p in a.parameters())


def test_alpha_batched_equals_unbatched():
    var = dict(kind="coupling")
    batch = Alpha(AlphaConfig(**var), 3, 4, 2, make_generators([7, 8, 9]))
    alone = Alpha(AlphaConfig(**var), 1, 4, 2, make_generators([8]))
    x = torch.randn(3, 6, 4, dtype=torch.float64)
    v = torch.randn(3, 6, 2, dtype=torch.float64)
    assert torch.allclose(batch(x, v)[1:2], alone(x[1:2], v[1:2]), atol=1e-14)


def test_alpha_config_errors():
    for bad in (dict(kind="affine"), dict(s_mode="clip"), dict(s_max=0.0), dict(activation="gelu")):
        with pytest.raises(ConfigError, match="valid|must"):
            AlphaConfig(**bad)
    with pytest.raises(DataShapeError):
        _alpha(dict(kind="linear")).set_u_eq(torch.zeros(5, dtype=torch.float64))


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_embedding_phi_zero_contains_x_and_projection_inverse(scale):
    gens = make_generators([1, 2])
    phi = Embedding(2, 3, 11, (16, 16), "relu", gens)
    x = torch.randn(2, 4, 5, 3, dtype=torch.float64) * scale
    z = phi(x)
    assert z.shape == (2, 4, 5, 11) and torch.equal(z[..., :3], x)
    assert phi(torch.zeros(2, 1, 3, dtype=torch.float64)).abs().max() < 1e-15
    assert torch.equal(ProjectionDecoder(3)(z), x)  # [I 0] is an exact left inverse
    dec = LearnedDecoder(2, 11, 3, (8,), generators=gens)
    assert dec(torch.zeros(2, 3, 11, dtype=torch.float64)).abs().max() < 1e-15
    assert not LearnedDecoder(2, 11, 3, (8,), anchored=False)(torch.zeros(2, 1, 11, dtype=torch.float64)).eq(0).all()


def test_embedding_identity_and_errors():
    x = torch.randn(2, 3, 4, dtype=torch.float64)
    assert torch.equal(Embedding(2, 4, 4)(x), x)
    with pytest.raises(ConfigError):
        Embedding(2, 4, 3)
    with pytest.raises(ConfigError, match="valid"):
        make_decoder("inverse", 2, 5, 3)
