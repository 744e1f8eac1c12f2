"""Scenario generation: seeded, documented distributions; pushes applied as specified; mismatch arms."""

import dataclasses

import mujoco
import numpy as np
import pytest
from rollout_fixtures import RowwisePolicy, heldout_record, table_plant

from arm_imitation.errors import ConfigError
from arm_imitation.eval.scenarios import (
    SCENARIOS,
    ScenarioConfig,
    build_batch,
    demo_case,
    describe,
    mismatch_models,
    perturbed_starts,
    push_schedule,
)
from arm_imitation.sim.engine import EngineConfig, Push, RolloutBatch, simulate
from arm_imitation.sim.pd import JointPD
from arm_imitation.sim.plant import Plant, scaled_model


@pytest.fixture(scope="module")
def plant_case():
    rec = heldout_record()
    plant = Plant.from_demo(rec.mjcf_xml, rec.metadata)
    return plant, demo_case(2, rec.q, rec.qd, plant)


def test_perturbed_starts_distribution_and_seeding(plant_case):
    plant, case = plant_case
    cfg = ScenarioConfig(n_perturbed=2000, perturb_radius=0.02, seed=5)
    q0, qd0 = perturbed_starts(plant, case, cfg)
    offsets = plant.kin.fk(q0) - case.ee[0]
    r = np.linalg.norm(offsets, axis=1)
    assert r.max() <= 0.02 + 1e-12
    assert np.mean(r <= 0.02 / np.sqrt(2)) == pytest.approx(0.5, abs=0.04)  # area-uniform: half inside r/√2
    assert abs(np.mean(offsets[:, 0])) < 1e-3 and abs(np.mean(offsets[:, 1])) < 1e-3
    assert np.all(np.sign(q0[:, 1]) == np.sign(case.q[0, 1]))  # demo's elbow branch
    np.testing.assert_array_equal(qd0, np.repeat(case.qd[:1], 2000, axis=0))
    again, _ = perturbed_starts(plant, case, cfg)
    np.testing.assert_array_equal(again, q0)
    other, _ = perturbed_starts(plant, case, dataclasses.replace(cfg, seed=6))
    assert not np.allclose(other, q0)


def test_push_schedule_documented(plant_case):
    _, case = plant_case
    cfg = ScenarioConfig(n_pushes=50, push_force=5.0, push_steps=2, seed=1)
    pushes = push_schedule(case, cfg)
    lo, hi = round(0.25 * (case.n_steps - 1)), round(0.75 * (case.n_steps - 1))
    for i, p in enumerate(pushes):
        assert p.body == ("upper_arm", "forearm")[i % 2]
        assert np.linalg.norm(p.force) == pytest.approx(5.0) and p.force[2] == 0.0
        assert lo <= p.start_step <= hi and p.n_steps == 2
    assert describe(cfg, 0.05)["push_impulse_Ns"] == pytest.approx(0.5)
    assert push_schedule(case, cfg) == pushes


def test_mismatch_models_scale_mass_inertia_damping(plant_case):
    plant, _ = plant_case
    base = plant.model
    m = scaled_model(base, 1.2, 0.8)
    for name in ("upper_arm", "forearm"):
        assert m.body(name).mass[0] == pytest.approx(1.2 * base.body(name).mass[0], rel=1e-15)
        np.testing.assert_allclose(m.body(name).inertia, 1.2 * base.body(name).inertia, rtol=1e-15)
    np.testing.assert_allclose(m.dof_damping, 0.8 * base.dof_damping, rtol=1e-15)
    assert base.body("forearm").mass[0] == pytest.approx(0.6258052565950868)  # original untouched
    # gravity torque at the goal (vertical arm) scales with the link masses
    g = []
    for model in (base, m):
        d = mujoco.MjData(model)
        d.qpos[:] = plant.q_goal
        mujoco.mj_forward(model, d)
        g.append(d.qfrc_bias.copy())
    np.testing.assert_allclose(g[1], 1.2 * g[0], rtol=1e-12)
    names = [n for n, _ in mismatch_models(plant, ScenarioConfig())]
    assert names == ["m0.8_d0.8", "m0.8_d1.2", "m1.2_d0.8", "m1.2_d1.2"]
    with pytest.raises(ConfigError):
        scaled_model(base, 0.0, 1.0)


def test_build_batch_layout(plant_case):
    plant, case = plant_case
    cfg = ScenarioConfig(n_perturbed=3, n_pushes=2, extra_time=1.0)
    b = build_batch(plant, case, SCENARIOS, cfg, "m2")
    assert b.scenario == ("nominal",) + ("perturbed",) * 3 + ("pushes",) * 2 + ("mismatch",) * 4
    assert b.names[0] == "nominal/demo2" and b.names[1] == "perturbed/demo2_000"
    assert b.n_steps == case.n_steps + 20
    np.testing.assert_array_equal(b.q0[0], case.q[0])
    assert list(b.model_index) == [0] * 6 + [1, 2, 3, 4] and len(b.models) == 4
    assert b.meta[-1] == {"mismatch": [1.2, 1.2]} and b.meta[4]["push"]["n_steps"] == 2
    only = build_batch(plant, case, ("nominal",), cfg, "m2")
    assert only.names == ("nominal/demo2",)
    with pytest.raises(ConfigError, match="valid"):
        build_batch(plant, case, ("sideways",), cfg, "m2")
    with pytest.raises(ConfigError, match="no rollout"):
        build_batch(plant, case, ("perturbed",), dataclasses.replace(cfg, n_perturbed=0), "m2")


def test_push_applied_exactly_as_specified():
    """The engine's push equals a plain MjData loop setting xfrc_applied itself, bitwise, and rollouts
    are identical to the unpushed one until the push starts."""
    plant = table_plant()
    pd = JointPD(plant.q_goal, kp=4.0, kd=0.5)
    q0 = plant.q_goal + np.array([0.1, -0.1])
    push = Push("forearm", 5, 2, (3.0, -4.0, 0.0))
    batch = RolloutBatch(("a", "b"), ("x", "x"), np.array([q0, q0]), np.zeros((2, 2)), n_steps=15, pushes=(None, push))
    res = simulate(plant, pd, batch, EngineConfig(threads=1, lyapunov=False))
    np.testing.assert_array_equal(res.q[0, :6], res.q[1, :6])  # sample 6 is the first after the push began
    assert np.abs(res.q[0, 7] - res.q[1, 7]).max() > 1e-4
    m, d = plant.model, mujoco.MjData(plant.model)
    d.qpos[:] = q0
    mujoco.mj_forward(m, d)
    body = m.body("forearm").id
    for k in range(14):
        assert np.array_equal(d.qpos, res.q[1, k])
        d.ctrl[:] = np.clip(
            pd.act(d.qpos[None].copy(), d.qvel[None].copy())[0], -plant.torque_limits, plant.torque_limits
        )
        d.xfrc_applied[:] = 0.0
        if 5 <= k < 7:
            d.xfrc_applied[body, :3] = push.force
        mujoco.mj_step(m, d, nstep=plant.substeps)


def test_lockstep_with_real_policy_all_scenarios_bitwise(plant_case):
    """A batch with every scenario equals each rollout run alone (bitwise; row-wise policy evaluation)."""
    from rollout_fixtures import m2_run

    from arm_imitation.learn.deploy import load_policy

    plant, case = plant_case
    policy = RowwisePolicy(load_policy(m2_run()))
    cfg = ScenarioConfig(n_perturbed=2, n_pushes=2, extra_time=0.0)
    full = build_batch(plant, case, SCENARIOS, cfg, "m2")
    short = dataclasses.replace(full, n_steps=30)
    res = simulate(plant, policy, short, EngineConfig(threads=2))
    for i in (1, 4, 7):  # a perturbed start, a push, a mismatch arm
        idx = short.model_index[i]
        one = dataclasses.replace(
            short,
            names=short.names[i : i + 1],
            scenario=short.scenario[i : i + 1],
            q0=short.q0[i : i + 1],
            qd0=short.qd0[i : i + 1],
            pushes=short.pushes[i : i + 1],
            model_index=np.array([idx]),
            meta=None,
        )
        alone = simulate(plant, policy, one, EngineConfig(threads=1))
        np.testing.assert_array_equal(alone.q[0], res.q[i])
        np.testing.assert_array_equal(alone.tau[0], res.tau[i])
        np.testing.assert_array_equal(alone.lyapunov[0], res.lyapunov[i])
