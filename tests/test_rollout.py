"""Lock-step rollout engine: exact plant and ZOH semantics, batch == one-at-a-time, failures flagged."""

import dataclasses

import mujoco
import numpy as np
import pytest
from rollout_fixtures import ReplayPolicy, RowwisePolicy, demo_dir, heldout_record, m2_run, table_plant

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.sim.engine import EngineConfig, RolloutBatch, simulate
from arm_imitation.sim.observer import RolloutBatchInfo, RolloutStep
from arm_imitation.sim.pd import JointPD
from arm_imitation.sim.plant import Plant


def _batch(q0, qd0=None, n_steps=20, **kw):
    q0 = np.atleast_2d(q0)
    qd0 = np.zeros_like(q0) if qd0 is None else np.atleast_2d(qd0)
    names = tuple(f"r/{i}" for i in range(len(q0)))
    return RolloutBatch(names, ("test",) * len(q0), q0, qd0, n_steps, **kw)


@pytest.fixture(scope="module")
def vertical():
    rec = heldout_record()
    return rec, Plant.from_demo(rec.mjcf_xml, rec.metadata)


def test_plant_from_demo_matches_metadata(vertical):
    rec, plant = vertical
    assert plant.substeps == 25 and plant.control_period == 0.05 and plant.variant == "vertical"
    np.testing.assert_array_equal(plant.q_goal, rec.metadata["q_goal"])
    np.testing.assert_allclose(plant.kin.fk(plant.q_goal), rec.metadata["goal_xy"], atol=1e-12)
    bad = dict(rec.metadata, physics_timestep=0.001)
    with pytest.raises(ConfigError, match="timestep"):
        Plant.from_demo(rec.mjcf_xml, bad)
    with pytest.raises(ConfigError, match="torque_limits"):
        Plant.from_demo(rec.mjcf_xml, dict(rec.metadata, torque_limits=[9.0, 3.0]))
    with pytest.raises(ConfigError, match="whole multiple"):
        Plant.from_demo(rec.mjcf_xml, dict(rec.metadata, control_period=0.051))
    with pytest.raises(ConfigError, match="lacks"):
        Plant.from_demo(rec.mjcf_xml, {k: v for k, v in rec.metadata.items() if k != "q_goal"})


def test_replaying_recorded_torques_reproduces_every_demo_bitwise():
    """Same MJCF, control period, substeps and ZOH as the recorder: the recorded states come back exactly."""
    from arm_imitation.data.writer import read_demo_dir

    for rec in read_demo_dir(demo_dir())[:4]:  # demo 0: clean, goal0, noise0, perturb0
        plant = Plant.from_demo(rec.mjcf_xml, rec.metadata)
        res = simulate(
            plant,
            ReplayPolicy(rec.tau),
            _batch(rec.q[0], rec.qd[0], len(rec.q)),
            EngineConfig(threads=1, lyapunov=False),
        )
        np.testing.assert_array_equal(res.q[0], rec.q)
        np.testing.assert_array_equal(res.qd[0], rec.qd)
        np.testing.assert_array_equal(res.tau[0], rec.tau)


def test_zero_policy_on_table_arm_stays_at_rest():
    plant = table_plant()
    q0 = np.array([[0.2, 1.0], [-1.0, 2.0]])
    res = simulate(plant, JointPD(plant.q_goal, 0.0, 0.0), _batch(q0, n_steps=40), EngineConfig(threads=1))
    assert np.abs(res.q - q0[:, None]).max() < 1e-12 and np.abs(res.qd).max() < 1e-12
    assert res.physics_steps == 2 * 39 * 25 and not res.failed.any()


def test_engine_equals_plain_mjdata_loop_with_real_policy(vertical):
    rec, plant = vertical
    from arm_imitation.learn.deploy import load_policy

    policy = load_policy(m2_run())
    res = simulate(plant, policy, _batch(rec.q[0], rec.qd[0], 30), EngineConfig(threads=1))
    m, d = plant.model, mujoco.MjData(plant.model)
    d.qpos[:], d.qvel[:] = rec.q[0], rec.qd[0]
    mujoco.mj_forward(m, d)
    for k in range(30):
        np.testing.assert_array_equal(res.q[0, k], d.qpos)
        tau = np.clip(
            policy.act(d.qpos[None].copy(), d.qvel[None].copy())[0], -plant.torque_limits, plant.torque_limits
        )
        np.testing.assert_array_equal(res.tau[0, k], tau)
        d.ctrl[:] = tau
        mujoco.mj_step(m, d, nstep=plant.substeps)
    assert res.lyapunov.shape == (1, 30) and np.all(np.isfinite(res.lyapunov))
    np.testing.assert_allclose(res.lyapunov[0, 0], policy.lyapunov(rec.q[:1], rec.qd[:1])[0], rtol=1e-14)


def test_lockstep_batch_equals_one_at_a_time(vertical):
    rec, plant = vertical
    from arm_imitation.learn.deploy import load_policy

    policy = load_policy(m2_run())
    rng = np.random.default_rng(0)
    q0 = rec.q[0] + 0.05 * rng.standard_normal((5, 2))
    qd0 = 0.2 * rng.standard_normal((5, 2))
    rowwise = RowwisePolicy(policy)
    full = simulate(plant, rowwise, _batch(q0, qd0, 40), EngineConfig(threads=2))
    for i in range(5):
        one = simulate(plant, rowwise, _batch(q0[i], qd0[i], 40), EngineConfig(threads=1))
        for key in ("q", "qd", "tau", "tau_cmd", "lyapunov", "ee"):
            np.testing.assert_array_equal(getattr(one, key)[0], getattr(full, key)[i], err_msg=key)
    # the plain batched policy differs from row-wise evaluation only by BLAS rounding
    batched = simulate(plant, policy, _batch(q0, qd0, 40), EngineConfig(threads=2))
    np.testing.assert_allclose(batched.q, full.q, rtol=0, atol=1e-10)


def test_failures_are_flagged_not_raised(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory on warnings
    plant = table_plant()
    pd = JointPD(plant.q_goal, kp=2.0, kd=0.3)
    q0 = np.array([plant.q_goal + 0.1, plant.q_goal - 0.1, plant.q_goal + 0.05])
    qd0 = np.array([[0.0, 0.0], [1e12, 0.0], [0.0, 0.0]])  # row 1: a "huge value" MuJoCo rejects
    res = simulate(plant, pd, _batch(q0, qd0, 12), EngineConfig(threads=2))
    assert list(res.failed) == [False, True, False]
    assert res.fail_step[1] == 0 and "mjWARN_BADQVEL" in res.fail_reason[1] and np.all(np.isnan(res.q[1]))
    alone = simulate(plant, pd, _batch(q0[[0, 2]], qd0[[0, 2]], 12), EngineConfig(threads=1))
    np.testing.assert_array_equal(alone.q, res.q[[0, 2]])  # healthy rollouts are unaffected

    from arm_imitation.sim.engine import Push

    blow = Push("forearm", 3, 1, (1e14, 0.0, 0.0))  # MuJoCo resets the exploding state and warns
    res = simulate(plant, pd, _batch(q0[:2], n_steps=8, pushes=(None, blow)), EngineConfig(threads=1))
    assert list(res.failed) == [False, True] and res.fail_step[1] == 4 and "mjWARN" in res.fail_reason[1]
    assert np.all(np.isfinite(res.q[1, :4])) and np.all(np.isnan(res.q[1, 4:]))

    class NaNForLargeError(JointPD):
        def act(self, q, qd):
            tau = super().act(q, qd)
            tau[np.abs(q[:, 0] - self.q_goal[0]) > 0.08] = np.nan
            return tau

    res = simulate(
        plant, NaNForLargeError(plant.q_goal, 2.0, 0.3), _batch(q0[[0, 2]], n_steps=5), EngineConfig(threads=1)
    )
    assert list(res.failed) == [True, False] and "non-finite" in res.fail_reason[0] and res.fail_step[0] == 1


def test_threads_do_not_change_results():
    plant = table_plant()
    pd = JointPD(plant.q_goal, kp=[[3.0, 0.5], [0.2, 1.0]], kd=0.4, u0=[0.1, -0.05])
    q0 = plant.q_goal + np.random.default_rng(1).uniform(-0.3, 0.3, size=(16, 2))
    a = simulate(plant, pd, _batch(q0, n_steps=25), EngineConfig(threads=1))
    b = simulate(plant, pd, _batch(q0, n_steps=25), EngineConfig(threads=2))
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.qd, b.qd)


class Recorder:
    """A real observer that keeps what it is told."""

    def __init__(self):
        self.info, self.steps, self.scores = None, [], None

    def on_start(self, info: RolloutBatchInfo) -> None:
        self.info = info

    def on_step(self, step: RolloutStep) -> None:
        self.steps.append(step)

    def on_end(self, scores: list[dict]) -> None:
        self.scores = scores


def test_observer_protocol_order_and_contents():
    plant = table_plant()
    pd = JointPD(plant.q_goal, kp=2.0, kd=0.3)
    q0 = np.array([plant.q_goal + 0.1, plant.q_goal - 0.2])
    obs = Recorder()
    res = simulate(
        plant,
        pd,
        _batch(q0, n_steps=8, label="pd"),
        EngineConfig(threads=1),
        [obs],
        scorer=lambda r: [{"final": float(r.q[i, -1, 0])} for i in range(2)],
    )
    assert obs.info.names == ("r/0", "r/1") and obs.info.policy_label == "pd" and obs.info.model_xml == plant.xml
    assert [s.step for s in obs.steps] == list(range(8))
    for k, s in enumerate(obs.steps):
        np.testing.assert_array_equal(s.q, res.q[:, k])
        np.testing.assert_allclose(s.t, 0.05 * k)
        np.testing.assert_array_equal(s.tau, res.tau[:, k - 1] if k else np.zeros((2, 2)))
        # body poses are MuJoCo's at this sample: the forearm origin is at the elbow
        elbow = plant.kin.l1 * np.stack([np.cos(s.q[:, 0]), np.sin(s.q[:, 0])], axis=1)
        np.testing.assert_allclose(s.xpos[:, plant.model.body("forearm").id, :2], elbow, atol=1e-12)
        np.testing.assert_allclose(s.ee, plant.kin.fk(s.q), atol=1e-15)
    assert obs.scores == [{"final": res.q[0, -1, 0]}, {"final": res.q[1, -1, 0]}]


def test_batch_validation():
    with pytest.raises(DataShapeError):
        RolloutBatch(("a",), ("x",), np.zeros((2, 2)), np.zeros((2, 2)), 5)
    with pytest.raises(ConfigError):
        RolloutBatch(("a", "a"), ("x", "x"), np.zeros((2, 2)), np.zeros((2, 2)), 5)
    with pytest.raises(ConfigError):
        RolloutBatch(("a",), ("x",), np.zeros((1, 2)), np.zeros((1, 2)), 5, model_index=np.array([1]))
    plant = table_plant()
    from arm_imitation.sim.engine import Push

    with pytest.raises(ConfigError, match="valid bodies"):
        simulate(
            plant,
            JointPD(plant.q_goal, 0, 0),
            _batch(plant.q_goal, n_steps=3, pushes=(Push("hand", 0, 1, (1.0, 0.0, 0.0)),)),
        )


def test_substeps_and_dataclass_replace_keep_semantics():
    plant = table_plant()
    slow = dataclasses.replace(plant, substeps=50, control_period=0.1)
    pd = JointPD(plant.q_goal, 3.0, 0.5)
    q0 = plant.q_goal + 0.2
    res = simulate(slow, pd, _batch(q0, n_steps=4), EngineConfig(threads=1))
    assert res.physics_steps == 3 * 50 and res.dt == 0.1
