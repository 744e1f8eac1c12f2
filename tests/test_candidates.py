"""Candidates: E seeds fitted side by side, one picked by validation and continued alone."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from rollout_fixtures import bc_run, m2_run
from train_fixtures import tiny_settings

from arm_imitation.errors import ConfigError
from arm_imitation.learn import policies
from arm_imitation.learn.deploy import numpy_policy
from arm_imitation.learn.loop import narrow_adam
from arm_imitation.learn.policies.bc import BC, BCConfig


def _batched(run, E: int):
    config = json.loads((run / "config.json").read_text())
    config["model"].update(n_models=E, seed=3)
    return config, policies.build(config)


@pytest.mark.parametrize("run", [m2_run, bc_run], ids=["m2", "bc"])
def test_a_picked_model_is_model_e_alone_in_torch_and_numpy(run):
    config, model = _batched(run(), 3)
    x = torch.randn(3, 11, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    kind = policies.kind(config["method"])
    u = kind.torch_policy(model, x)
    for e in range(3):
        cfg, one = policies.pick(config, model, e)
        assert cfg["model"]["n_models"] == 1 and cfg["model"]["seed"] == 3 + e and one.n_models == 1
        assert torch.equal(kind.torch_policy(one, x[e : e + 1])[0], u[e])
        u_np, _ = numpy_policy(cfg, one)._fast(x[e].numpy())
        np.testing.assert_allclose(u_np, u[e].numpy(), rtol=1e-12, atol=1e-12)
    assert config["model"]["n_models"] == 3  # the batched config is left as it was
    with pytest.raises(ConfigError, match="model index 3"):
        policies.pick(config, model, 3)


def test_the_narrowed_optimiser_continues_model_e_as_the_batched_one_does():
    g = torch.Generator().manual_seed(0)
    x, u = (
        torch.randn(3, 40, 4, dtype=torch.float64, generator=g),
        torch.randn(3, 40, 2, dtype=torch.float64, generator=g),
    )
    many = BC(BCConfig(n_models=3, seed=2))
    opt = torch.optim.Adam(many.parameters(), lr=1e-2)

    def step(model, optimiser, xs, us):
        optimiser.zero_grad()
        model.loss_terms(xs, us)["total"].sum().backward()
        optimiser.step()

    for _ in range(4):
        step(many, opt, x, u)
    _, one = policies.pick({"model": {"seed": 2}}, many, 1)
    one_opt = narrow_adam(opt, one.parameters(), 1)
    for _ in range(3):
        step(many, opt, x, u)
        step(one, one_opt, x[1:2], u[1:2])
    for a, b in zip(one.parameters(), many.parameters()):
        torch.testing.assert_close(a[0], b[1], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("method", ["m2", "bc"])
def test_training_keeps_the_validated_candidate_alone(tmp_path, method):
    from arm_imitation.learn.training import train

    out = tmp_path / "run"
    s = tiny_settings(out, method=method, max_iters=10, rounds=1, round_iters=5, val_demo=-1, val_every=5,
                      candidates=2, agg_perturbed=1, agg_pushes=0, agg_use="both", seed=4)  # fmt: skip
    code, m = train(s)
    assert code == 0
    first = [v for v in m["validation"] if v["round"] == 0]
    later = [v for v in m["validation"] if v["round"] > 0]
    assert first and all(len(v["candidates"]) == 2 and v["score"] == min(v["candidates"]) for v in first)
    assert later and all("candidates" not in v for v in later)  # one model after the first fit
    best = min(first, key=lambda v: v["score"])
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["model"]["n_models"] == 1 and cfg["model"]["seed"] == 4 + best["candidate"]
    assert m["selected"]["score"] == min(v["score"] for v in m["validation"])
    assert m["selected"].get("candidate", best["candidate"]) == best["candidate"]


def test_an_interrupted_fit_of_candidates_saves_one_model(tmp_path):
    from arm_imitation.learn.training import EXIT_INTERRUPTED, train

    out = tmp_path / "run"
    s = tiny_settings(out, max_iters=10, rounds=1, round_iters=5, val_demo=-1, val_every=50, candidates=3, stop_after=3)
    code, m = train(s)
    cfg = json.loads((out / "config.json").read_text())
    assert code == EXIT_INTERRUPTED and m["iterations"] == 3 and m["validation"] == []
    assert cfg["model"]["n_models"] == 1 and cfg["model"]["seed"] == s.seed  # nothing validated: model 0


def test_candidates_need_a_validation_demo():
    from arm_imitation.learn.config import TrainSettings

    with pytest.raises(ConfigError, match="validation demo with candidates"):
        TrainSettings(demo_dir="d", candidates=2, val_demo=None)
    with pytest.raises(ConfigError, match="candidates >= 1"):
        TrainSettings(demo_dir="d", candidates=0)
