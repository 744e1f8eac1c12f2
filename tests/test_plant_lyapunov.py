"""The plant Lyapunov term J_plant_lyap (learn.plant_loss): V = φᵀPφ along the arm's closed loop."""

import numpy as np
import pytest
import torch

from arm_imitation.errors import ConfigError
from arm_imitation.koopman.converse import lyapunov_P
from arm_imitation.koopman.m2 import M2, M2Config
from arm_imitation.learn.plant_loss import PlantStep, SimTerms, lyapunov_rise, plant_sim_loss
from arm_imitation.sim.plant import Plant


def _softplus_term(ratios: np.ndarray, tau: float) -> np.ndarray:
    """τ·softplus((r − 1)/τ) for V ratios r = V(x⁺)/V(x), computed stably in numpy."""
    return tau * np.logaddexp(0.0, (ratios - 1.0) / tau)


@pytest.mark.parametrize("seed", range(5))
def test_with_the_identity_embedding_the_term_depends_on_the_ratio_of_V_only(seed):
    rng = np.random.default_rng(seed)
    model = M2(M2Config(n_models=2, n_x=4, n_u=2, n_z=4, hidden=(6,), seed=seed))  # φ(x) = x
    x = torch.from_numpy(rng.normal(0, 10.0 ** rng.uniform(-3, 2), (2, 5, 4)))
    c = rng.uniform(0.2, 1.5, 3)  # x̂_{t+1} = c_t x̂_t: V scales by c_t², whatever P
    traj = [x]
    for ct in c:
        traj.append(ct * traj[-1])
    tau = 0.01
    got = lyapunov_rise(model, traj, tau).detach().numpy()
    assert got.shape == (2,)
    assert np.allclose(got, _softplus_term(c**2, tau).mean(), rtol=1e-10, atol=1e-15)


@pytest.mark.parametrize("seed", range(5))
def test_the_term_matches_V_from_the_lyapunov_solution_in_numpy(seed):
    rng = np.random.default_rng(seed)
    model = M2(M2Config(n_models=2, n_x=4, n_u=2, n_z=9, hidden=(8,), seed=seed))
    traj = [torch.from_numpy(rng.normal(0, 0.5, (2, 6, 4))) for _ in range(4)]
    tau = 0.02
    got = lyapunov_rise(model, traj, tau).detach().numpy()
    A_cl = model.matrices()[3].detach().numpy()
    for e in range(2):
        P = lyapunov_P(A_cl[e], np.eye(9))
        z = [model.encode(x).detach().numpy()[e] for x in traj]
        V = np.array([np.einsum("wi,ij,wj->w", zt, P, zt) for zt in z])  # (4, W)
        assert np.isclose(got[e], _softplus_term(V[1:] / V[:-1], tau).mean(), rtol=1e-9)


def test_a_window_at_the_goal_itself_keeps_the_term_finite():
    model = M2(M2Config(n_models=1, n_x=4, n_u=2, n_z=6, hidden=(5,), seed=2))
    x = torch.zeros(1, 3, 4, dtype=torch.float64).requires_grad_()  # φ(0) = 0: V = 0
    value = lyapunov_rise(model, [x, 2 * x, x + 1e-3], 0.005)
    value.sum().backward()
    assert torch.isfinite(value).all() and torch.isfinite(x.grad).all() and float(value.detach()) > 0


def test_the_term_is_differentiable_in_the_states_and_the_model():
    rng = np.random.default_rng(3)
    model = M2(M2Config(n_models=1, n_x=4, n_u=2, n_z=6, hidden=(5,), seed=3))
    traj = [torch.from_numpy(rng.normal(0, 0.5, (1, 3, 4))).requires_grad_() for _ in range(3)]
    assert torch.autograd.gradcheck(lambda *t: lyapunov_rise(model, list(t), 0.05), traj)
    lyapunov_rise(model, traj, 0.05).sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in model.embedding.parameters())


def _setup():
    plant = Plant.build()
    q_goal, xs, us = np.array([0.3, 1.2]), np.array([0.5, 0.8, 2.0, 3.0]), np.array([4.0, 1.5])
    step = PlantStep(plant.rigid_arm(), q_goal, xs, us, plant.torque_limits, plant.control_period, substeps=2)
    X = torch.from_numpy(np.random.default_rng(1).normal(0, 0.3, (1, 12, 4)))
    idx = torch.tensor([[0, 1, 2], [5, 6, 7], [9, 10, 11]])
    gain = torch.tensor([[-0.8, 0.1, -0.5, 0.0], [0.2, -0.6, 0.0, -0.4]], dtype=torch.float64)
    return step, X, idx, lambda x: x @ gain.T


def test_sim_terms_share_one_rollout_and_leave_the_simulation_term_as_it_was():
    step, X, idx, torque = _setup()
    model = M2(M2Config(n_models=1, n_x=4, n_u=2, n_z=6, hidden=(5,), seed=0))
    alone = SimTerms(step, X, idx, c_sim=0.7)(torque)
    assert list(alone) == ["plant_sim"] and alone["plant_sim"][0] == 0.7
    assert torch.equal(alone["plant_sim"][1], plant_sim_loss(torque, step, X, idx))  # the same bits
    both = SimTerms(step, X, idx, c_sim=0.7, c_lyap=2.0, tau=0.01, model=model)(torque)
    assert torch.equal(both["plant_sim"][1], alone["plant_sim"][1]) and both["plant_lyap"][0] == 2.0
    assert float(both["plant_lyap"][1].detach()) > 0
    lyap_only = SimTerms(step, X, idx, c_sim=0.0, c_lyap=1.0, tau=0.01, model=model)(torque)
    assert list(lyap_only) == ["plant_lyap"] and torch.equal(lyap_only["plant_lyap"][1], both["plant_lyap"][1])
    none = SimTerms(step, X, idx[:0], c_sim=0.7, c_lyap=1.0, model=model)(torque)
    assert {k: v[1].tolist() for k, v in none.items()} == {"plant_sim": [0.0], "plant_lyap": [0.0]}


def test_drawn_windows_are_a_seeded_unbiased_estimate_of_every_window():
    step, X, idx, torque = _setup()
    full = plant_sim_loss(torque, step, X, idx)
    assert torch.equal(SimTerms(step, X, idx, c_sim=1.0, max_windows=3)(torque)["plant_sim"][1], full)  # W = 3
    alone = [plant_sim_loss(torque, step, X, idx[w : w + 1]) for w in range(3)]
    assert torch.allclose(sum(alone) / 3, full, rtol=1e-12)
    drawn = SimTerms(step, X, idx, c_sim=1.0, max_windows=1)
    torch.manual_seed(7)
    values = [drawn(torque)["plant_sim"][1] for _ in range(300)]
    torch.manual_seed(7)
    assert all(torch.equal(v, drawn(torque)["plant_sim"][1]) for v in values)  # seeded: the same draws
    assert all(any(torch.equal(v, a) for a in alone) for v in values)  # each value is one window's
    counts = [sum(torch.equal(v, a) for v in values) for a in alone]
    assert min(counts) > 60  # every window is drawn (expected 100 each)
    from arm_imitation.learn.config import TrainSettings

    with pytest.raises(ConfigError, match="sim_windows >= 0"):
        TrainSettings(demo_dir="d", sim_windows=-1)


def test_settings_refuse_the_plant_lyapunov_term_where_it_cannot_serve():
    from arm_imitation.learn.config import TrainSettings

    TrainSettings(demo_dir="d", c_plant_lyap=1.0)
    for bad in ({"method": "bc"}, {"state": "task", "alpha_dynamics": "none"}):
        with pytest.raises(ConfigError, match="c_plant_lyap"):
            TrainSettings(demo_dir="d", c_plant_lyap=1.0, **bad)
    for tau in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigError, match="lyap_tau"):
            TrainSettings(demo_dir="d", lyap_tau=tau)
    for weight in (-1.0, float("inf"), float("nan")):
        with pytest.raises(ConfigError, match="loss weights"):
            TrainSettings(demo_dir="d", c_plant_lyap=weight)
    with pytest.raises(ConfigError, match="finite"):
        TrainSettings(demo_dir="d", method="bc", c4=float("inf"))  # refused before anything is written
