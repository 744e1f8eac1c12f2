"""The closed-loop imitation pipeline on real MuJoCo recordings: the replayed expert's labels, on-policy
aggregation, recoveries and rest episodes, gain labels, training with validation selection and
rounds, and the evaluation's diagnostics, expert row and plant section of the certificate."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from rollout_fixtures import ReplayPolicy, demo_dir, m2_run
from train_fixtures import tiny_settings

from arm_imitation.eval.diagnostics import failure_class
from arm_imitation.eval.scoring import Criteria


def _rec(name):
    from arm_imitation.data.writer import read_demo

    return read_demo(demo_dir() / f"{name}.mcap")


def _labeller(name="demo_0", goal=False):
    from arm_imitation.data.replay import recorded_expert
    from arm_imitation.sim.labeller import ExpertLabeller

    rec = _rec(name)
    r = recorded_expert(rec.metadata, rec.mjcf_xml)
    return rec, ExpertLabeller(r.expert, r.goal_ref if goal else r.path_ref)


@pytest.mark.parametrize("name", ["demo_0", "demo_1_noise0", "demo_2_perturb0", "demo_0_goal0"])
def test_labels_of_recorded_states_equal_the_recorded_labels(name):
    rec, lab = _labeller(name, goal="goal" in name)
    assert np.array_equal(lab.labels(rec.q, rec.qd), rec.tau_expert)


def test_time_indexed_expert_reproduces_the_recorded_demo_and_phase_labels_do_not_chase():
    from arm_imitation.sim.engine import EngineConfig, RolloutBatch, simulate
    from arm_imitation.sim.labeller import TimeIndexedExpert

    rec, lab = _labeller()
    batch = RolloutBatch(("nominal/x",), ("nominal",), rec.q[:1], rec.qd[:1], len(rec.q))
    res = simulate(lab.expert.plant, TimeIndexedExpert(lab), batch, EngineConfig(threads=1, lyapunov=False))
    assert np.array_equal(res.q[0], rec.q) and np.array_equal(res.tau[0], rec.tau)
    q, qd = np.repeat(rec.q[:1], 30, axis=0), np.repeat(rec.qd[:1], 30, axis=0)  # stuck at the start
    assert np.allclose(lab.labels(q, qd, mode="phase"), rec.tau_expert[0], atol=1e-9)  # the demo's own label
    assert np.abs(lab.labels(q, qd)[-1] - rec.tau_expert[0]).max() > 0.1  # the same-time expert pulls ahead


def _sides(demos=(0, 1)):
    from arm_imitation.learn.aggregation import training_sides
    from arm_imitation.sim.plant import Plant

    rec = _rec("demo_0")
    plant = Plant.from_demo(rec.mjcf_xml, rec.metadata)
    return plant, training_sides(demo_dir(), list(demos), plant)


def test_collected_transitions_are_real_and_labelled_by_the_expert():
    from arm_imitation.learn.aggregation import AggregationConfig, collect, rest_episodes
    from arm_imitation.learn.batches import masked_batch
    from arm_imitation.learn.dataset import Normalizer
    from arm_imitation.learn.deploy import load_policy

    policy, (plant, sides) = load_policy(m2_run()), _sides()
    eps = collect(plant, policy, sides, AggregationConfig(n_perturbed=1, n_pushes=1), 0)
    assert len(eps) == 2 * 3 and {e["kind"] for e in eps} == {"dagger"}
    assert np.allclose(eps[0]["u_expert"], sides[0].labeller.labels(eps[0]["q"], eps[0]["qd"]), atol=0)
    assert all(np.all(np.abs(e["u"]) <= plant.torque_limits) for e in eps)  # the torque the arm received
    rest = rest_episodes(plant, sides, policy.state, n_per_demo=2, duration=0.3)
    assert len(rest) == 4 and all(np.all(r["u"] == 0) for r in rest)
    assert np.all(rest[0]["x"][0, 2:] == 0) and np.any(rest[0]["x"][-1, 2:] != 0)  # vertical board: it falls
    b = masked_batch(eps + rest, Normalizer(policy.x_scale, policy.u_scale))
    assert not b["cl"].any() and b["ident"].any() and b["labelled"].sum() == sum(len(e["x"]) for e in eps)


def test_recovery_episodes_apply_the_expert_label_and_enter_the_closed_loop_terms():
    from arm_imitation.learn.aggregation import AggregationConfig, collect
    from arm_imitation.learn.batches import masked_batch
    from arm_imitation.learn.dataset import Normalizer
    from arm_imitation.learn.deploy import load_policy

    policy, (plant, sides) = load_policy(m2_run()), _sides((0,))
    cfg = AggregationConfig(n_perturbed=0, n_pushes=0, recovery_steps=5, recovery_every=40, use="ident")
    eps = collect(plant, policy, sides, cfg, 0)
    rec = [e for e in eps if e["kind"] == "recovery"]
    assert rec and all(np.array_equal(e["u"], e["u_expert"]) and len(e["x"]) == 6 for e in rec)
    b = masked_batch(eps, Normalizer(policy.x_scale, policy.u_scale))
    assert not b["labelled"][0, : len(eps[0]["x"])].any()  # use="ident": the on-policy episode has no label
    assert b["cl"][0].sum() == sum(len(e["x"]) - 1 for e in rec)


def test_push_recoveries_are_the_experts_own_transitions_after_each_push():
    from arm_imitation.eval.scenarios import ScenarioConfig, push_schedule
    from arm_imitation.learn.aggregation import PUSH_SEED, push_recoveries
    from arm_imitation.learn.batches import masked_batch
    from arm_imitation.learn.dataset import Normalizer
    from arm_imitation.learn.deploy import load_policy
    from arm_imitation.sim.engine import EngineConfig, RolloutBatch, simulate

    policy, (plant, sides) = load_policy(m2_run()), _sides((0,))
    eps = push_recoveries(plant, sides, policy.state, n_per_demo=2)
    case = sides[0].case
    assert len(eps) == 2 and all(e["kind"] == "recovery" and np.array_equal(e["u"], e["u_expert"]) for e in eps)
    for e, push in zip(eps, push_schedule(case, ScenarioConfig(n_pushes=2, seed=PUSH_SEED))):
        k = push.start_step + push.n_steps  # the push's end; the episode runs to 1 s past the demo
        assert len(e["x"]) == case.n_steps + round(1.0 / plant.control_period) - k
        assert np.abs(e["qd"][0] - case.qd[k]).max() > 1e-3  # the push moved the arm
        batch = RolloutBatch(("replay",), ("replay",), e["q"][:1], e["qd"][:1], len(e["x"]))
        res = simulate(plant, ReplayPolicy(e["u"]), batch, EngineConfig(threads=1, lyapunov=False))
        assert np.allclose(res.q[0], e["q"], atol=1e-9) and np.allclose(res.qd[0], e["qd"], atol=1e-9)  # no push in it
    b = masked_batch(eps, Normalizer(policy.x_scale, policy.u_scale))
    assert b["cl"].sum() == sum(len(e["x"]) - 1 for e in eps) and b["labelled"].sum() == sum(len(e["x"]) for e in eps)
    short = push_recoveries(plant, sides, policy.state, n_per_demo=2, window=0.5)  # 0.5 s: 10 periods, 11 samples
    assert [len(e["x"]) for e in short] == [min(11, len(e["x"])) for e in eps]
    assert all(np.array_equal(a["x"], e["x"][: len(a["x"])]) for a, e in zip(short, eps))


def test_failure_classes():
    crit, lim = Criteria(), np.array([8.0, 3.0])
    far, near = np.full(40, 0.05), np.full(40, 0.01)
    rest, moving, tau0 = np.zeros(40), np.full(40, 0.02), np.zeros((40, 2))
    assert failure_class({"converged": True}, near, rest, tau0, lim, 0.05, crit) == "converged"
    assert failure_class({"diverged": True}, far, rest, tau0, lim, 0.05, crit) == "diverged"
    assert failure_class({}, near, rest, tau0 + 9.0, lim, 0.05, crit) == "saturated"
    assert failure_class({}, near, rest, tau0, lim, 0.05, crit) == "offset_at_rest"
    assert failure_class({}, far, rest, tau0, lim, 0.05, crit) == "stalled_away"
    assert failure_class({}, near, moving, tau0, lim, 0.05, crit) == "oscillating"


def test_policy_jacobian_matches_autograd():
    from arm_imitation.learn.gain_labels import policy_jacobian

    W = torch.randn(2, 4, 2, dtype=torch.float64)
    X = torch.randn(2, 5, 4, dtype=torch.float64)
    J = policy_jacobian(lambda x: torch.tanh(x @ W) ** 2, X, h=1e-5)
    for e in range(2):
        for p in range(5):
            ref = torch.autograd.functional.jacobian(lambda x, w=W[e]: torch.tanh(x @ w) ** 2, X[e, p])
            assert torch.allclose(J[e, p], ref, atol=1e-8)


def test_gain_labels_at_rest_are_the_expert_jacobian_without_projection():
    from arm_imitation.learn.dataset import DatasetConfig, load_dataset
    from arm_imitation.learn.gain_labels import expert_jacobian, gain_targets

    data = load_dataset(demo_dir(), DatasetConfig(holdout=(2,)))
    plant, sides = _sides()
    labs = {s.case.index: {"path": s.labeller, "goal": s.goal_labeller} for s in sides}
    q_goal = np.asarray(plant.q_goal)
    t = gain_targets(data.train_episodes, labs, data.norm, q_goal, n_samples=40, seed=0, where="rest")
    assert len(t["X"]) == 40 and np.allclose(t["P"], np.eye(4))  # at rest: the full Jacobian
    J = expert_jacobian(labs[0]["goal"], 0, q_goal, np.zeros(2)) * data.norm.x_scale / data.norm.u_scale[:, None]
    nearest = np.argmin(np.linalg.norm(t["X"], axis=1))  # the sample nearest to the goal
    assert np.allclose(t["J"][nearest], J, rtol=0.05, atol=0.05 * np.abs(J).max())
    moving = gain_targets(data.train_episodes, labs, data.norm, q_goal, n_samples=200, seed=0, where="all")
    assert not np.allclose(moving["P"], np.eye(4))  # moving samples project out the path's direction


@pytest.mark.parametrize("method", ["m2", "bc"])
def test_rounds_with_validation_and_the_evaluation_diagnostics(tmp_path, method):
    from arm_imitation.eval.evaluate import EvalConfig, evaluate_runs
    from arm_imitation.eval.scenarios import ScenarioConfig
    from arm_imitation.learn.training import train

    out = tmp_path / "run"
    s = tiny_settings(out, method=method, max_iters=10, rounds=1, round_iters=5, val_demo=-1, val_every=5,
                      loss_closed_loop="both", loss_identification="both", id_horizon=3, cl_mask="label",
                      alpha_bound=True, rest_per_demo=1, push_episodes=1, agg_perturbed=1, agg_pushes=0,
                      lr_schedule="cosine",
                      c_gain=0.1, gain_samples=16, agg_use="ident" if method == "m2" else "both",
                      val_pushes=1, c_plant=1.0 if method == "m2" else 0.0,
                      plant_samples=32, c_plant_sim=0.5, sim_horizon=2,
                      c_plant_lyap=0.5 if method == "m2" else 0.0)  # fmt: skip
    code, m = train(s)
    assert code == 0 and len(m["rounds"]) == 2 and m["rounds"][0]["collected_episodes"] == 2
    assert {v["n_rollouts"] for v in m["validation"]} == {1 + 4 + 1}  # nominal, 4 perturbed starts, a push
    assert ("plant" in m["loss_history"][-1]) == (method == "m2") and "plant_sim" in m["loss_history"][-1]
    assert ("plant_lyap" in m["loss_history"][-1]) == (method == "m2")
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["data"]["holdout"] == [2] and cfg["data"]["validation"] == [1] and cfg["data"]["train_demos"] == [0]
    assert cfg["training"]["rounds"] == 1 and m["selected"]["score"] == min(v["score"] for v in m["validation"])
    ev = evaluate_runs([out], None, EvalConfig(scenario=ScenarioConfig(n_perturbed=2, n_pushes=1), threads=1))
    recs = [r for rs in ev["scenarios"].values() for r in rs]
    assert all("failure_class" in r and "end_vs_expert_mm" in r for r in recs)
    assert ev["expert"]["aggregate"]["nominal"]["expert"]["nse_task_median"] < 1e-12  # it reproduces its demo
    check = ev["plant_check"]["m2-coupling_s0" if method == "m2" else "bc_s0"]
    if method == "m2":
        assert all(r["model_nse_state"] is not None for r in recs)
        u = np.asarray(cfg["model"]["alpha"]["u_max"]) * np.asarray(cfg["normalization"]["u_scale"])
        assert np.allclose(u, cfg["plant"]["torque_limits"])
        assert max(max(r["max_torque_ratio"]) for r in recs) <= 1.0 + 1e-12  # bounded α: never past the limit
        pc = check["plant_certificate"]
        assert 0 <= pc["decrease_fraction"] <= 1 and pc["n_samples"] > 100 and isinstance(pc["passed"], bool)
        from arm_imitation.eval.evaluate import load_run

        run = load_run(out, None)
        (case,) = run.cases
        v = run.policy.lyapunov(case.q, case.qd)
        assert pc["demo_V"] == [
            {"demo": 2, "max_rel_increase": np.diff(v).max() / v[0], "rising_fraction": np.mean(np.diff(v) > 0)}
        ]
    else:
        assert "plant_certificate" not in check and "model_nse_state" not in recs[0]


def test_the_evaluation_additions_change_no_score():
    from arm_imitation.eval.evaluate import EvalConfig, evaluate_runs
    from arm_imitation.eval.scenarios import ScenarioConfig

    sc = ScenarioConfig(n_perturbed=1, n_pushes=1)
    off = dict(diagnostics=False, expert_row=False, plant_certificate=False)
    plain = evaluate_runs([m2_run()], None, EvalConfig(scenario=sc, threads=1, **off))
    full = evaluate_runs([m2_run()], None, EvalConfig(scenario=sc, threads=1))
    assert "expert" not in plain and "expert" in full
    timing = ("wall_time_s", "batch_wall_time_s")
    for s, recs in plain["scenarios"].items():
        for a, b in zip(recs, full["scenarios"][s]):
            assert {k: v for k, v in a.items() if k not in timing} == {k: b[k] for k in a if k not in timing}
        for label, agg in plain["aggregate"][s].items():
            assert agg == {k: full["aggregate"][s][label][k] for k in agg}


def test_paper_presets_select_the_one_loop_and_bc_skips_rounds_that_feed_nothing():
    from arm_imitation.learn.config import TrainSettings
    from arm_imitation.learn.policies import PRESETS

    default = TrainSettings(demo_dir="d")
    assert default.extended() and default.aggregation_rounds() == 2
    assert TrainSettings(demo_dir="d", method="bc").aggregation_rounds() == 0  # agg_use ident: no BC data
    for name in ("m2_paper", "m2_linear_paper", "bc_paper"):
        paper = TrainSettings(demo_dir="d", **PRESETS[name])
        assert not paper.extended() and paper.max_iters == 1500 and paper.aggregation_rounds() == 0


def test_cli_preset_sets_the_recipe_options_and_resume_is_refused(tmp_path, capsys):
    import os
    import subprocess
    import sys
    from pathlib import Path

    from arm_imitation.cli.train_policy import main
    from arm_imitation.learn.policies import PRESETS

    repo, out = Path(__file__).resolve().parents[1], tmp_path / "preset"
    argv = ["--demos", str(demo_dir()), "--preset", "bc_aggregated", "--max-iters", "6", "--val-every", "3"]
    argv += ["--round-iters", "2", "--no-progress", "--no-plots", "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(repo), MUJOCO_GL="egl")
    cmd = [sys.executable, "-m", "arm_imitation.cli.train_policy", *argv]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=repo, timeout=120)
    assert res.returncode == 0, res.stderr
    settings = json.loads((out / "settings.json").read_text())
    assert {k: settings[k] for k in PRESETS["bc_aggregated"]} == PRESETS["bc_aggregated"]
    assert settings["max_iters"] == 6 and settings["round_iters"] == 2  # the options beat the preset
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["training"]["agg_use"] == "both" and cfg["data"]["validation"] == [1]
    rounds = json.loads((out / "metrics.json").read_text())["rounds"]
    assert [r["round"] for r in rounds] == [0, 1, 2] and rounds[-1]["end_step"] == 10  # BC ran its two rounds
    assert main([*argv, "--resume"]) == 2
    assert "--resume is not supported" in capsys.readouterr().err
