"""policy.py: the deployment interface equals the trained torch model, holds the goal exactly, and
its Lyapunov value decreases along the model's closed loop."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from train_fixtures import SHAPE, tiny_demos, trained_run

from arm_imitation.errors import CheckpointError, DataShapeError
from arm_imitation.learn import policies
from arm_imitation.learn.checkpoint import load_policy_files, seal
from arm_imitation.learn.dataset import DatasetConfig, load_dataset
from arm_imitation.learn.deploy import load_policy

RUNS = {
    "m2_coupling": {},
    "m2_linear": {"alpha": "linear"},
    "m2_computed_torque": {"alpha_dynamics": "computed_torque"},
    "bc": {"method": "bc"},
    "m2_task_proj": {"state": "task", "decoder": "projection"},
}


@pytest.fixture(scope="module")
def data():
    return load_dataset(tiny_demos() / SHAPE, DatasetConfig())


@pytest.fixture(scope="module", params=list(RUNS))
def run(request):
    return request.param, trained_run(request.param, **RUNS[request.param])


def _states(data, n=50):
    rng = np.random.default_rng(0)
    return rng.normal(size=(n, 2)) * 0.2 + 1.0, rng.normal(size=(n, 2))


def test_act_equals_the_torch_policy(run, data):
    name, path = run
    pol = load_policy(path)
    cfg, tens = load_policy_files(path)
    model = policies.rebuild(cfg, tens)
    q, qd = _states(data)
    x = pol.state(q, qd)
    with torch.no_grad():
        x_n = torch.from_numpy(x / pol.x_scale)[None]
        ref = policies.kind(cfg["method"]).torch_policy(model, x_n)[0].numpy() * pol.u_scale
    tau = pol.act(q, qd)
    assert tau.shape == (50, 2)
    assert np.allclose(tau, ref, rtol=1e-12, atol=1e-12)
    rows = np.stack([pol.act(q[i : i + 1], qd[i : i + 1])[0] for i in range(5)])
    assert np.allclose(rows, tau[:5], rtol=1e-13, atol=1e-13)  # batched == one at a time


def test_state_matches_the_training_state(run, data):
    _, path = run
    pol = load_policy(path)
    q_goal = np.asarray(pol.config["plant"]["q_goal"])
    assert np.allclose(pol.state(q_goal[None], np.zeros((1, 2))), 0.0, atol=1e-15)
    ep = data.train_episodes[0]
    if pol.state_space == "joint":
        assert np.allclose(pol.state(ep["x"][:, :2] + q_goal, ep["x"][:, 2:]), ep["x"], atol=1e-15)


def test_goal_is_an_exact_equilibrium_torque(run):
    name, path = run
    pol = load_policy(path)
    q_goal = np.asarray(pol.config["plant"]["q_goal"])[None]
    tau = pol.act(q_goal, np.zeros((1, 2)))[0]
    if name == "bc":
        assert np.all(np.isfinite(tau))  # BC has no such guarantee
    else:  # φ(0) = 0 -> v = 0 -> u = u_eq (anchored coupling and linear-with-offset)
        assert np.allclose(tau, pol.u_eq, rtol=0, atol=1e-12)
        assert np.allclose(pol.u_eq, pol.config["u_eq"])


def test_act_lifted_is_act_and_lifted_in_one_pass(run, data):
    """The torque and φ(x) of one network pass equal act's and lifted's bit for bit (None for BC)."""
    pol = load_policy(run[1])
    q, qd = _states(data)
    tau, z = pol.act_lifted(q, qd)
    assert np.array_equal(tau, pol.act(q, qd))
    assert (z is None) if run[0] == "bc" else np.array_equal(z, pol.lifted(q, qd))


def test_lyapunov_value_decreases_along_the_model_closed_loop(run, data):
    name, path = run
    pol = load_policy(path)
    q, qd = _states(data)
    V = pol.lyapunov(q, qd)
    if name == "bc":
        assert np.all(np.isnan(V)) and pol.lifted(q, qd) is None
        return
    cert = pol.certificate
    Acl, P = np.array(cert["A_CL"]), np.array(cert["P"])
    assert np.allclose(P, pol.P, atol=1e-12)
    z = pol.lifted(q, qd)
    assert np.allclose(V, np.einsum("bi,ij,bj->b", z, P, z))
    q_goal = np.asarray(pol.config["plant"]["q_goal"])[None]
    assert pol.lyapunov(q_goal, np.zeros((1, 2)))[0] == pytest.approx(0.0, abs=1e-20)
    assert np.all(V > 0)
    z1 = z @ Acl.T
    V1 = np.einsum("bi,ij,bj->b", z1, P, z1)
    Q = np.asarray(cert.get("Q", np.eye(len(P))))
    assert np.all(V1 - V <= -np.einsum("bi,ij,bj->b", z, Q, z) * (1 - 1e-9))  # P − A_CLᵀPA_CL = Q


def test_bad_inputs_and_mismatches_are_refused(tmp_path):
    path = trained_run("m2_coupling")
    pol = load_policy(path)
    with pytest.raises(DataShapeError, match=r"\(B, 2\)"):
        pol.act(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(CheckpointError, match="variant"):
        pol.check_compatible({"variant": "table"})
    pol.check_compatible({"variant": pol.config["plant"]["variant"], "q_goal": pol.config["plant"]["q_goal"]})
    with pytest.raises(CheckpointError, match="expected 'bc'"):
        load_policy(path, expected={"method": "bc"})
    bad = tmp_path / "bad"
    shutil.copytree(path, bad)
    cfg = json.loads((bad / "config.json").read_text())
    cfg["model"]["n_z"] = cfg["model"]["n_z"] + 1  # config no longer describes the weights
    (bad / "config.json").write_text(json.dumps(seal(cfg)))
    with pytest.raises(CheckpointError, match="do not rebuild"):
        load_policy(bad)


def test_foreign_certificate_is_refused(tmp_path):
    src = trained_run("m2_coupling")
    bad = tmp_path / "bad"
    shutil.copytree(src, bad)
    cert = json.loads((bad / "certificate.json").read_text())
    cert["K"][0][0] += 1e-3
    (bad / "certificate.json").write_text(json.dumps(cert))
    with pytest.raises(CheckpointError, match="does not belong to this checkpoint.*K differs"):
        load_policy(bad)
