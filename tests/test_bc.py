"""bc.py: batched == unbatched, exact gradients, and learning on a real recording."""

from __future__ import annotations

import numpy as np
import torch
from train_fixtures import SHAPE, tiny_demos

from arm_imitation.learn import policies
from arm_imitation.learn.dataset import DatasetConfig, load_dataset, padded
from arm_imitation.learn.policies import bc
from arm_imitation.learn.policies.bc import BC, BCConfig


def test_batched_models_equal_single_models():
    x = torch.randn(3, 17, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    many = BC(BCConfig(n_models=3, seed=5))
    for e in range(3):
        one = BC(BCConfig(n_models=1, seed=5 + e))
        assert torch.equal(one(x[e : e + 1])[0], many(x)[e])


def test_gradients_match_finite_differences():
    model = BC(BCConfig(hidden=(5, 5), seed=1))
    g = torch.Generator().manual_seed(2)
    x = torch.randn(1, 9, 4, dtype=torch.float64, generator=g)
    u = torch.randn(1, 9, 2, dtype=torch.float64, generator=g)
    w = model.net.weights[0]

    def f(w0):
        with torch.no_grad():
            w.copy_(w0)
        return model.loss_terms(x, u)["total"].sum()

    w0 = w.detach().clone()
    model.zero_grad()
    f(w0).backward()
    grad = w.grad.clone()
    h = 1e-6
    for idx in [(0, 0, 0), (0, 3, 4), (0, 2, 1)]:
        d = torch.zeros_like(w0)
        d[idx] = h
        fd = (f(w0 + d) - f(w0 - d)).item() / (2 * h)
        assert abs(fd - grad[idx].item()) < 1e-7 * max(1.0, abs(fd))


def test_bc_learns_the_expert_torque_on_real_demos():
    torch.set_num_threads(1)
    data = load_dataset(tiny_demos() / SHAPE, DatasetConfig())
    model = BC(BCConfig(seed=0))
    batch = policies.expand(padded(data.train_episodes, data.norm), 1)
    loss = bc.loss_fn(model, batch)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    first = float(loss()["total"].detach())
    for _ in range(150):
        opt.zero_grad()
        loss()["total"].sum().backward()
        opt.step()
    last = float(loss()["total"].detach())
    assert last < 0.2 * first
    # the MSE is the torque-space imitation error in normalised units
    x = torch.from_numpy(data.train.x / data.norm.x_scale)[None]
    u_hat = model.torque(x)[0].detach().numpy() * data.norm.u_scale
    rmse = np.sqrt(((u_hat - data.train.u_expert) ** 2).sum(1).mean())
    assert rmse < np.sqrt(((data.train.u_expert - data.train.u_expert.mean(0)) ** 2).sum(1).mean())
