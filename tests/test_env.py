"""The dm_control environment: dm_env API, physics readouts, and rollout-policy's rollouts reproduced."""

import dataclasses

import numpy as np
import pytest
from dm_env import StepType
from rollout_fixtures import RowwisePolicy, demo_dir, heldout_record, m2_run

from arm_imitation.env.suite import EnvConfig, demo_source, evaluate, joint_policy, load, run_episode
from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.eval.evaluate import EvalConfig, evaluate_runs, load_run
from arm_imitation.eval.scenarios import ScenarioConfig, build_batch
from arm_imitation.sim.engine import EngineConfig, simulate

SMALL = ScenarioConfig(n_perturbed=2, n_pushes=2, mismatch=((0.8, 1.2), (1.2, 0.8)))


def _env(**kw):
    return load(shape="Angle", demo=2, demos=demo_dir(), scenarios=SMALL, **kw)


def test_m2_policy_through_the_env_reproduces_rollout_policys_nominal_rollout():
    run = m2_run()
    lr = load_run(run, demo_dir())
    case = lr.cases[0]
    batch = build_batch(lr.plant, case, ("nominal",), SMALL, "m2")
    engine = simulate(lr.plant, lr.policy, batch, EngineConfig(threads=1))
    episode = run_episode(_env(scenario="nominal"), joint_policy(lr.policy))
    np.testing.assert_allclose(episode["q"], engine.q[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(episode["qd"], engine.qd[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(episode["tau_cmd"], engine.tau_cmd[0, :-1], rtol=0, atol=1e-9)
    metrics = evaluate_runs([run], demo_dir(), EvalConfig(scenarios=("nominal",), scenario=SMALL, plant_check=False))
    cli = metrics["scenarios"]["nominal"][0]
    env = evaluate(joint_policy(lr.policy), EnvConfig(demo=case.index, demos=demo_dir(), scenarios=SMALL), ("nominal",))
    for key in ("nse_task", "path_rms_mm", "dtw_mm", "final_dist_mm", "start_dist_mm"):
        assert env[0][key] == pytest.approx(cli[key], rel=1e-9, abs=1e-12), key
    assert env[0]["converged"] == cli["converged"] and 0 <= env[0]["return"] <= len(episode["reward"])


@pytest.mark.parametrize("scenario", ["perturbed", "pushes", "mismatch"])
def test_every_scenario_rollout_is_the_engines_bit_for_bit(scenario):
    """Same seeded starts, pushes and scaled arms as rollout-policy (row-wise policy: no BLAS batching)."""
    lr = load_run(m2_run(), demo_dir())
    policy = RowwisePolicy(lr.policy)
    batch = build_batch(lr.plant, lr.cases[0], (scenario,), SMALL, "m2")
    engine = simulate(lr.plant, policy, batch, EngineConfig(threads=1, lyapunov=False))
    for i in range(len(batch.names)):
        episode = run_episode(_env(scenario=scenario, index=i), joint_policy(policy))
        np.testing.assert_array_equal(episode["q"], engine.q[i])
        np.testing.assert_array_equal(episode["qd"], engine.qd[i])


def test_dm_env_api_specs_step_types_and_time_limit():
    env = _env()
    obs_spec, act_spec = env.observation_spec(), env.action_spec()
    np.testing.assert_array_equal(act_spec.maximum, [8.0, 3.0])
    first = env.reset()
    assert first.step_type == StepType.FIRST and first.reward is None
    for name, spec in obs_spec.items():
        assert first.observation[name].shape == spec.shape == (2,) and first.observation[name].dtype == np.float64
    n_steps = env.task.spec.n_steps
    steps = [env.step(np.zeros(2)) for _ in range(n_steps - 1)]
    assert [s.step_type for s in steps[:-1]] == [StepType.MID] * (n_steps - 2)
    assert steps[-1].step_type == StepType.LAST and steps[-1].discount == 1.0
    assert all(0.0 <= s.reward <= 1.0 for s in steps)
    assert env.step(np.zeros(2)).step_type == StepType.FIRST  # dm_env: a step after LAST resets
    with pytest.raises(DataShapeError, match="finite torques"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(DataShapeError, match="finite torques"):
        env.step(np.zeros(3))


def test_replaying_the_demos_torques_rewrites_the_demo_with_reward_one():
    """The demo's start and its recorded torques, open loop: the recorded states come back exactly."""
    rec = heldout_record()
    env = _env()
    step, k = env.reset(), 0
    np.testing.assert_array_equal(step.observation["joint_angles"], rec.q[0])
    while not step.last():
        step = env.step(rec.tau[min(k, len(rec.tau) - 1)])
        k += 1
        if k < len(rec.q):
            np.testing.assert_array_equal(step.observation["joint_angles"], rec.q[k])
            np.testing.assert_allclose(step.observation["end_effector"], rec.ee[k], rtol=0, atol=1e-12)
            assert step.reward == 1.0


def test_physics_readouts_agree_with_the_plant():
    env = _env(scenario="perturbed", index=1)
    env.reset()
    physics, plant = env.physics, demo_source("Angle", 2, "vertical", demo_dir())[0]
    q, qd = physics.joint_angles(), physics.joint_velocities()
    ee, ee_vel = plant.ee(q, qd)
    np.testing.assert_allclose(physics.end_effector(), ee, rtol=0, atol=1e-12)
    np.testing.assert_allclose(physics.end_effector_velocity(), ee_vel, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(physics.goal(), plant.goal_xy)
    np.testing.assert_allclose(physics.to_goal(), plant.goal_xy - ee, rtol=0, atol=1e-12)
    frames = plant.link_frames(plant.new_data(q, qd))
    for body, (pos, quat) in physics.link_frames().items():
        np.testing.assert_allclose(pos, frames[body][0], atol=1e-12)
        np.testing.assert_allclose(quat, frames[body][1], atol=1e-12)
    assert physics.copy().goal().tolist() == plant.goal_xy.tolist()


def test_push_and_mismatch_options_change_the_simulated_arm():
    lr = load_run(m2_run(), demo_dir())
    push = build_batch(lr.plant, lr.cases[0], ("pushes",), SMALL, "m2").pushes[1]
    env = _env(scenario="pushes", index=1)
    assert env.task.spec.push == push and push.body == "forearm"
    heavy = _env(scenario="mismatch", index=1).physics
    np.testing.assert_allclose(heavy.named.model.body_mass["forearm"], 1.2 * lr.plant.model.body("forearm").mass)
    np.testing.assert_allclose(heavy.model.dof_damping, 0.8 * lr.plant.model.dof_damping)


def test_in_memory_demo_is_the_recorded_clean_demo():
    plant, case = demo_source("Angle", 2, "vertical", None)
    rec = heldout_record()
    np.testing.assert_array_equal(case.q, rec.q)
    np.testing.assert_array_equal(case.qd, rec.qd)
    assert plant.xml == rec.mjcf_xml


def test_bad_options_are_refused_with_the_valid_choices():
    with pytest.raises(ConfigError, match="valid: .*'shape'"):
        load(shapes="Angle")
    with pytest.raises(ConfigError, match="Angle"):
        EnvConfig(shape="angle")
    with pytest.raises(ConfigError, match="nominal"):
        EnvConfig(scenario="wind")
    with pytest.raises(ConfigError, match="index 0..1"):
        _env(scenario="pushes", index=2)
    with pytest.raises(ConfigError, match="demo must be in 0..6"):
        dataclasses.replace(EnvConfig(), demo=7)
