"""The handover supervisor: the regulator's maths, its convergence on the MuJoCo arm, the supervisor's
switching rule on a real trained M2 run, and the convergence it guarantees on the arm even for a
policy that destabilises it."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from rollout_fixtures import bc_run, demo_dir, heldout_record, m2_run, table_plant

from arm_imitation.data.writer import read_demo
from arm_imitation.errors import ConfigError
from arm_imitation.eval.evaluate import load_run
from arm_imitation.eval.plant_check import linearise
from arm_imitation.eval.scenarios import ScenarioConfig, build_batch, demo_case
from arm_imitation.eval.scoring import Criteria, converged
from arm_imitation.learn.checkpoint import load_policy_files, save_policy
from arm_imitation.learn.deploy import load_policy
from arm_imitation.learn.handover import HANDOVER_REASONS, GoalRegulator, Handover, HandoverConfig
from arm_imitation.sim.engine import RolloutBatch, simulate
from arm_imitation.sim.plant import Plant


def _vertical_plant() -> Plant:
    rec = heldout_record()
    return Plant.from_demo(rec.mjcf_xml, rec.metadata)


def _regulator(plant: Plant, cfg: HandoverConfig | None = None) -> GoalRegulator:
    cfg = cfg or HandoverConfig()
    return GoalRegulator(plant.rigid_arm(), plant.q_goal, cfg.kp, cfg.kd)


def _random_batch(plant: Plant, n: int, seed: int, seconds: float = 3.0) -> RolloutBatch:
    """n starts: joints within ±0.5 rad of the goal, velocities within ±1 rad/s."""
    rng = np.random.default_rng(seed)
    q0 = plant.q_goal + rng.uniform(-0.5, 0.5, (n, 2))
    qd0 = rng.uniform(-1.0, 1.0, (n, 2))
    steps = int(round(seconds / plant.control_period))
    return RolloutBatch(tuple(f"r{i}" for i in range(n)), ("random",) * n, q0, qd0, steps)


def _all_converged(plant: Plant, res) -> list[bool]:
    dist = np.linalg.norm(res.ee - plant.goal_xy, axis=-1)
    speed = np.linalg.norm(res.ee_vel, axis=-1)
    return [converged(dist[i], speed[i], res.dt, Criteria()) for i in range(len(dist))]


def test_regulator_commands_exactly_its_acceleration():
    plant = _vertical_plant()
    reg = _regulator(plant)
    rng = np.random.default_rng(0)
    for scale in (1e-3, 1.0, 10.0):
        q = plant.q_goal + scale * rng.normal(size=(64, 2))
        qd = scale * rng.normal(size=(64, 2))
        a = plant.rigid_arm().acceleration(q, qd, reg.act(q, qd), np)
        np.testing.assert_allclose(a, 100.0 * (plant.q_goal - q) - 20.0 * qd, rtol=1e-10, atol=1e-9 * scale)
    np.testing.assert_allclose(
        reg.act(plant.q_goal, np.zeros(2)),
        plant.rigid_arm().torque(plant.q_goal[None], np.zeros((1, 2)), np.zeros((1, 2)), np),
    )


@pytest.mark.parametrize("board", ["vertical", "table"])
def test_regulator_converges_on_the_arm_from_random_starts(board):
    """Locally exponentially stable at the goal (the MuJoCo closed loop's one-period Jacobian has
    spectral radius ≈ 0.70, the expert's error pole), and convergent from random starts."""
    plant = _vertical_plant() if board == "vertical" else table_plant()
    J, F = linearise(plant, _regulator(plant), np.r_[plant.q_goal, 0.0, 0.0])
    np.testing.assert_allclose(F, np.r_[plant.q_goal, 0.0, 0.0], atol=1e-9)
    assert max(abs(np.linalg.eigvals(J))) < 0.75
    res = simulate(plant, _regulator(plant), _random_batch(plant, 32, seed=1))
    assert not res.failed.any()
    assert all(_all_converged(plant, res))


def test_config_and_policy_are_checked():
    bad_values = ({"kappa": 0.5}, {"kappa": np.inf}, {"terminal": 1.0}, {"terminal": -0.1}, {"arm_terminal": 1.0})
    bad_times = ({"lag": -1}, {"lag": 2.5}, {"lag": True}, {"budget": -0.5}, {"budget": np.nan})
    for bad in (*bad_values, *bad_times, {"kp": 0.0}, {"kd": -1.0}):
        with pytest.raises(ConfigError):
            HandoverConfig(**bad)
    plant = _vertical_plant()
    with pytest.raises(ConfigError, match="M2"):
        Handover(load_policy(bc_run()), _regulator(plant), HandoverConfig(), 4)


def _heldout_batch(plant: Plant):
    rec = heldout_record()
    case = demo_case(2, rec.q, rec.qd, plant)
    cfg = ScenarioConfig(n_perturbed=6, n_pushes=4)
    return build_batch(plant, case, ("nominal", "perturbed", "pushes"), cfg, "m2")


@pytest.mark.parametrize("lag", [0, 3])
def test_switching_rule_on_a_trained_run(lag):
    """Before its handover step every row satisfies V_k ≤ κ V̂_{max(k−d, 0)}, V̂_k > η V̂_0,
    V_k ≥ η_arm V̂_0 and k < T_M2 (V̂ from the model's own closed loop A_CLᵏ φ(x_0)); at that step one
    of them fails; from then on the commanded torque is the regulator's at the measured state, before
    it the policy's."""
    plant, policy = _vertical_plant(), load_policy(m2_run())
    cfg = HandoverConfig(kappa=1.5, terminal=1e-2, arm_terminal=1e-2, lag=lag, budget=0.5)
    batch = _heldout_batch(plant)
    demo_steps = batch.n_steps // 2
    sup = Handover(policy, _regulator(plant, cfg), cfg, len(batch.names), demo_steps)
    assert sup.budget_steps == int(np.ceil(0.5 * demo_steps))
    res = simulate(plant, sup, batch)
    A, P = np.asarray(policy.certificate["A_CL"]), policy.P
    for i in range(len(batch.names)):
        q, qd, T = res.q[i], res.qd[i], int(res.fail_step[i])
        z = policy.lifted(q[:T], qd[:T])
        zh = np.stack([np.linalg.matrix_power(A, k) @ z[0] for k in range(T)])
        V, Vh = (np.einsum("ti,ij,tj->t", w, P, w) for w in (z, zh))
        Vh_lag = Vh[np.maximum(np.arange(T) - lag, 0)]
        tests = np.stack(
            [
                V <= cfg.kappa * Vh_lag,
                Vh > cfg.terminal * Vh[0],
                V >= cfg.arm_terminal * Vh[0],
                np.arange(T) < sup.budget_steps,
            ]
        )
        ok = tests.all(0)
        k = int(sup.handover_step[i])
        end = T if k < 0 else k
        assert ok[:end].all() and (k < 0 or not ok[k])
        first_failed = None if k < 0 else HANDOVER_REASONS[int(np.argmin(tests[:, k]))]
        assert sup.handover_reason[i] == first_failed
        np.testing.assert_allclose(res.tau_cmd[i, :end], policy.act(q[:end], qd[:end]), rtol=1e-12, atol=1e-12)
        if k >= 0:
            np.testing.assert_allclose(res.tau_cmd[i, k:T], _regulator(plant, cfg).act(q[k:T], qd[k:T]), rtol=1e-12)
    assert (sup.handover_step >= 0).any()


class _Destabilised:
    """A trained M2 policy (its V, φ and certificate) whose torque is pushed away from the goal."""

    def __init__(self, policy, regulator: GoalRegulator) -> None:
        self.policy, self.regulator = policy, regulator
        self.P, self.certificate = policy.P, policy.certificate

    def lifted(self, q, qd):
        return self.policy.lifted(q, qd)

    def lyapunov(self, q, qd):
        return self.policy.lyapunov(q, qd)

    def act_lifted(self, q, qd):
        return self.act(q, qd), self.lifted(q, qd)

    def act(self, q, qd):
        gravity = self.regulator.arm.torque(q, qd, np.zeros_like(q), np)
        return 2 * gravity - self.regulator.act(q, qd)


@pytest.mark.parametrize("seed", [2, 3])
def test_handover_makes_a_destabilising_policy_converge_on_the_arm(seed):
    """The guarantee on the nominal arm: whatever the policy does, V leaves the model's envelope or the
    model's own V̂ arrives, and the regulator brings every rollout to the goal."""
    plant = _vertical_plant()
    policy, reg = load_policy(m2_run()), _regulator(plant)
    bad = _Destabilised(policy, reg)
    batch = _random_batch(plant, 24, seed=seed, seconds=5.0)
    plain = simulate(plant, bad, batch)
    assert not any(_all_converged(plant, plain))
    sup = Handover(bad, reg, HandoverConfig(), len(batch.names))
    res = simulate(plant, sup, batch)
    assert (sup.handover_step >= 0).all() and not res.failed.any()
    assert all(_all_converged(plant, res))


def test_a_run_without_stored_demo_lengths_gets_its_budget_from_the_demo_files(tmp_path):
    """Runs written before config.json stored the seen demos' lengths: load_run reads those demos'
    files (checked against the recorded SHA-256) and finds the same budget."""
    config, tensors = load_policy_files(m2_run())
    del config["data"]["demo_steps"]
    save_policy(tmp_path, tensors, config)
    shutil.copy(m2_run() / "certificate.json", tmp_path / "certificate.json")
    assert load_run(tmp_path, demo_dir()).demo_steps == load_run(m2_run(), demo_dir()).demo_steps


def test_budget_is_the_shortest_training_demo_and_ends_every_m2_phase():
    """load_run's ``demo_steps`` is the shortest demonstration the run trained or validated on (never the
    held-out one; none for BC); under a budget every row is handed over by ``budget × demo_steps``,
    even a policy that holds the arm inside the envelope away from the goal."""
    lr = load_run(m2_run(), demo_dir())
    data = lr.policy.config["data"]
    seen = sorted({*data["train_demos"], *data.get("validation", [])})
    assert not set(seen) & set(data["holdout"])
    lengths = {str(k): len(read_demo(demo_dir() / f"demo_{k}.mcap").q) for k in seen}
    assert data["demo_steps"] == lengths and lr.demo_steps == min(lengths.values())  # stored at training
    assert load_run(bc_run(), demo_dir()).demo_steps is None
    plant = lr.plant
    reg = _regulator(plant)
    batch = _random_batch(plant, 8, seed=4, seconds=3.0)
    hold = GoalRegulator(reg.arm, batch.q0[0], 100.0, 20.0)
    frozen = _Destabilised(lr.policy, reg)
    frozen.act = hold.act  # keeps every row near its start, far from the goal
    cfg = HandoverConfig(kappa=1e6, terminal=0.0, budget=0.25)
    sup = Handover(frozen, reg, cfg, len(batch.names), demo_steps=batch.n_steps)
    res = simulate(plant, sup, batch)
    assert (sup.handover_step >= 0).all() and (sup.handover_step <= sup.budget_steps).all()
    assert set(sup.handover_reason) == {"budget"}
    assert all(_all_converged(plant, res))
