"""Closed-form two-link dynamics against MuJoCo, and the computed-torque α built on it."""

import mujoco
import numpy as np
import pytest
import torch

from arm_imitation.errors import ConfigError
from arm_imitation.koopman.alpha import Alpha, AlphaConfig
from arm_imitation.koopman.nets import make_generators
from arm_imitation.sim.arm import ArmConfig
from arm_imitation.sim.plant import Plant, rigid_arm, scaled_model
from arm_imitation.task.dynamics import RigidArm


def _states(rng, n):
    q = np.stack([rng.uniform(-2.9, 2.9, n), rng.uniform(0.1, 2.8, n)], -1)  # inside the joint ranges
    return q, rng.normal(0, 4, (n, 2)), rng.normal(0, 30, (n, 2))


@pytest.mark.parametrize("variant", ["vertical", "table"])
@pytest.mark.parametrize("mass_scale", [0.8, 1.0, 1.2])
def test_closed_form_matches_mujoco_inverse_dynamics_and_mass_matrix(variant, mass_scale):
    model = scaled_model(Plant.build(ArmConfig(variant=variant)).model, mass_scale, 1.5)
    arm, data = rigid_arm(model), mujoco.MjData(model)
    q, qd, a = _states(np.random.default_rng(1), 50)
    for i in range(len(q)):
        data.qpos[:], data.qvel[:], data.qacc[:] = q[i], qd[i], a[i]
        mujoco.mj_inverse(model, data)
        full = np.zeros((2, 2))
        mujoco.mj_fullM(model, data, full)
        m11, m12, m22 = arm.mass_matrix(q[i], np)
        np.testing.assert_allclose([[m11, m12], [m12, m22]], full, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(arm.bias(q[i], qd[i], np), data.qfrc_bias - data.qfrc_passive, atol=1e-12)
        np.testing.assert_allclose(arm.torque(q[i], qd[i], a[i], np), data.qfrc_inverse, rtol=1e-12, atol=1e-12)


def test_forward_dynamics_inverts_inverse_dynamics_in_numpy_and_torch():
    arm = rigid_arm(Plant.build().model)
    q, qd, a = _states(np.random.default_rng(2), 1000)
    for scale in (1e-3, 1.0, 1e3):
        tau = arm.torque(q, qd, a * scale, np)
        np.testing.assert_allclose(arm.acceleration(q, qd, tau, np), a * scale, rtol=1e-9, atol=1e-9)
    t = [torch.from_numpy(v) for v in (q, qd, a)]
    np.testing.assert_allclose(arm.torque(*t, torch).numpy(), arm.torque(q, qd, a, np), rtol=1e-14, atol=1e-13)


@pytest.mark.parametrize("variant", ["vertical", "table"])
def test_one_control_period_of_the_closed_form_follows_mujoco(variant):
    plant = Plant.build(ArmConfig(variant=variant))
    arm, data, rng = plant.rigid_arm(), mujoco.MjData(plant.model), np.random.default_rng(3)
    q, qd = np.stack([rng.uniform(-2.0, 2.0, 40), rng.uniform(0.4, 2.4, 40)], -1), rng.normal(0, 1, (40, 2))
    tau = rng.uniform(-0.5, 0.5, (40, 2)) * plant.torque_limits
    rel = {}
    for n in (5, 25):
        q1, qd1 = arm.step(
            torch.from_numpy(q), torch.from_numpy(qd), torch.from_numpy(tau), plant.control_period, n, torch
        )
        err = []
        for i in range(len(q)):
            mujoco.mj_resetData(plant.model, data)
            data.qpos[:], data.qvel[:], data.qfrc_applied[:] = q[i], qd[i], tau[i]
            for _ in range(plant.substeps):
                mujoco.mj_step(plant.model, data)
            x1, x0 = np.r_[data.qpos, data.qvel], np.r_[q[i], qd[i]]
            err.append(np.linalg.norm(np.r_[q1[i].numpy(), qd1[i].numpy()] - x1) / np.linalg.norm(x1 - x0))
        rel[n] = np.median(err)
    assert rel[25] < 0.01 and rel[5] < 0.03 and rel[25] < rel[5]  # semi-implicit Euler vs implicitfast


def test_rigid_arm_rejects_what_the_closed_form_does_not_describe():
    model = Plant.build().model
    model.dof_armature[0] = 0.01
    with pytest.raises(ConfigError, match="armature"):
        rigid_arm(model)
    with pytest.raises(ConfigError, match="masses"):
        RigidArm(l1=0.3, masses=(1.0, -1.0), com=(0.1, 0.1), inertia=(1, 1), damping=(0, 0), gravity=(0, 0))


def _ct_alpha(kind: str, E: int = 2) -> Alpha:
    plant = Plant.build()
    spec = {
        "arm": plant.rigid_arm().as_dict(),
        "q_goal": plant.q_goal.tolist(),
        "x_scale": [0.5, 0.8, 2.0, 3.0],
        "u_scale": [4.0, 1.5],
        "a_scale": [20.0, 30.0],
    }
    alpha = Alpha(AlphaConfig(kind=kind, dynamics=spec), E, 4, 2, make_generators(range(E)))
    alpha.set_u_eq(torch.tensor([0.7, 0.2], dtype=torch.float64))
    return alpha


@pytest.mark.parametrize("kind", ["linear", "coupling"])
def test_computed_torque_alpha_is_the_arm_inverse_dynamics_with_exact_inverse(kind):
    alpha = _ct_alpha(kind)
    g = torch.Generator().manual_seed(3)
    x, v = (
        torch.randn(2, 40, 4, generator=g, dtype=torch.float64),
        torch.randn(2, 40, 2, generator=g, dtype=torch.float64),
    )
    with torch.no_grad():
        u = alpha(x, v)
    torch.testing.assert_close(alpha.inverse(x, u), v, rtol=1e-11, atol=1e-11)
    x0 = torch.zeros(2, 1, 4, dtype=torch.float64)
    torch.testing.assert_close(
        alpha(x0, torch.zeros(2, 1, 2, dtype=torch.float64))[:, 0], alpha.u_eq, atol=1e-13, rtol=0
    )
    fast = alpha.numpy(1)
    np.testing.assert_allclose(fast(x[1].numpy(), v[1].numpy()), u[1].numpy(), rtol=1e-13, atol=1e-13)
    spec = alpha.config.dynamics
    if kind == "linear":  # u = (M(q) a + c(q, q̇)) / u_scale with a = a_scale ⊙ (v + w_eq)
        arm = RigidArm(**spec["arm"])
        xs, q_goal = np.asarray(spec["x_scale"]), np.asarray(spec["q_goal"])
        xp = x[0].numpy() * xs
        a = (v[0].numpy() + alpha.w_eq()[0].numpy()) * spec["a_scale"]
        want = arm.torque(q_goal + xp[:, :2], xp[:, 2:], a, np) / spec["u_scale"]
        np.testing.assert_allclose(u[0].numpy(), want, rtol=1e-12, atol=1e-12)


def test_computed_torque_alpha_config_errors():
    with pytest.raises(ConfigError, match="bounded"):
        AlphaConfig(dynamics=_ct_alpha("linear").config.dynamics, u_max=(1.0, 1.0))
    with pytest.raises(ConfigError, match="dynamics"):
        AlphaConfig(dynamics={"arm": {}})


def test_trained_computed_torque_policy_commands_the_acceleration_mujoco_executes():
    """The deployed policy's torque, applied to the MuJoCo arm, gives exactly the joint acceleration
    its α commands (normalisation, goal offset and dynamics read from the demo's MJCF)."""
    from train_fixtures import trained_run

    from arm_imitation.learn.deploy import load_policy

    policy = load_policy(trained_run("m2_computed_torque", alpha_dynamics="computed_torque"))
    spec = policy.config["model"]["alpha"]["dynamics"]
    plant = Plant.build(ArmConfig(variant=policy.config["plant"]["variant"]))
    rng = np.random.default_rng(4)
    q = policy._q_goal + rng.normal(0, 0.05, (20, 2))
    qd = rng.normal(0, 0.2, (20, 2))
    tau = policy.act(q, qd)
    x_n = policy.state(q, qd) / policy.x_scale
    a_cmd = policy._fast.alpha.stage.inverse(x_n, tau / policy.u_scale, np) * spec["a_scale"]
    data = mujoco.MjData(plant.model)
    for i in range(len(q)):
        assert np.all(np.abs(tau[i]) < plant.torque_limits)
        data.qpos[:], data.qvel[:], data.ctrl[:] = q[i], qd[i], tau[i]
        mujoco.mj_forward(plant.model, data)
        np.testing.assert_allclose(data.qacc, a_cmd[i], rtol=1e-9, atol=1e-9)


def test_settings_refuse_computed_torque_and_plant_terms_the_closed_form_arm_cannot_serve():
    from arm_imitation.learn.config import TrainSettings

    with pytest.raises(ConfigError, match="alpha_dynamics none with state task"):
        TrainSettings(demo_dir="d", state="task")
    with pytest.raises(ConfigError, match="alpha_dynamics none with alpha_bound"):
        TrainSettings(demo_dir="d", alpha_bound=True)
    TrainSettings(demo_dir="d", state="task", alpha_dynamics="none")
    TrainSettings(demo_dir="d", method="bc", state="task")
    for bad in ({"method": "bc"}, {"state": "task", "alpha_dynamics": "none"}):
        with pytest.raises(ConfigError, match="c_plant"):
            TrainSettings(demo_dir="d", c_plant=1.0, **bad)
    TrainSettings(demo_dir="d", method="bc", c_plant_sim=1.0)  # the simulation term serves any policy kind
    with pytest.raises(ConfigError, match="c_plant_sim"):
        TrainSettings(demo_dir="d", c_plant_sim=1.0, state="task", alpha_dynamics="none")


def test_plant_step_works_in_normalised_units_and_clips_to_the_actuator_limits():
    from arm_imitation.learn.plant_loss import PlantStep

    plant = Plant.build()
    q_goal, xs, us = np.array([0.3, 1.2]), np.array([2.0, 3.0, 5.0, 7.0]), np.array([4.0, 1.5])
    step = PlantStep(plant.rigid_arm(), q_goal, xs, us, plant.torque_limits, plant.control_period)
    rng = np.random.default_rng(4)
    x_n, u_n = torch.from_numpy(rng.normal(0, 0.2, (30, 4))), torch.from_numpy(rng.normal(0, 3, (30, 2)))
    tau = np.clip(u_n.numpy() * us, -plant.torque_limits, plant.torque_limits)
    x = x_n.numpy() * xs
    q1, qd1 = plant.rigid_arm().step(x[:, :2] + q_goal, x[:, 2:], tau, plant.control_period, 5, np)
    want = np.concatenate([q1 - q_goal, qd1], -1) / xs
    np.testing.assert_allclose(step(x_n, u_n).numpy(), want, rtol=1e-12, atol=1e-12)
    assert np.any(np.abs(u_n.numpy() * us) > plant.torque_limits)  # some torques were clipped


def test_tube_states_are_a_seeded_subset_of_the_valid_states_optionally_jittered():
    from arm_imitation.learn.plant_loss import tube_states

    T = 500
    mask = torch.zeros(1, 1, T, dtype=torch.bool)
    mask[..., ::2] = True  # odd samples are separators
    X = torch.arange(T, dtype=torch.float64)[None, None, :, None].repeat(1, 1, 1, 4)
    batch = {"mask": mask, "X": X}
    a, b = tube_states(batch, 100, seed=3), tube_states(batch, 100, seed=3)
    assert a.shape == (1, 100, 4) and torch.equal(a, b) and bool((a[..., 0] % 2 == 0).all())
    assert torch.equal(tube_states(batch, 10_000, seed=3)[0, :, 0], X[0, 0, ::2, 0])  # at most every valid one
    j = tube_states(batch, 100, seed=3, jitter=0.5)
    assert abs(float((j - a).std()) - 0.5) < 0.1 and torch.equal(j, tube_states(batch, 100, seed=3, jitter=0.5))


def test_plant_simulation_loss_is_zero_on_the_policy_own_closed_loop_and_differentiable():
    from arm_imitation.learn.plant_loss import PlantStep, plant_sim_loss

    plant = Plant.build()
    q_goal, xs, us = np.array([0.3, 1.2]), np.array([0.5, 0.8, 2.0, 3.0]), np.array([4.0, 1.5])
    step = PlantStep(plant.rigid_arm(), q_goal, xs, us, plant.torque_limits, plant.control_period, substeps=3)
    gain = torch.tensor([[-0.8, 0.1, -0.5, 0.0], [0.2, -0.6, 0.0, -0.4]], dtype=torch.float64, requires_grad=True)
    torque = lambda x: x @ gain.T  # noqa: E731  (normalised torque of a linear state feedback)
    rng = np.random.default_rng(5)
    x = torch.from_numpy(rng.normal(0, 0.3, (2, 4)))  # two episodes of 9 samples, end to end with a separator
    path = [x]
    with torch.no_grad():
        for _ in range(8):
            path.append(step(path[-1], torque(path[-1])))
    X = torch.cat([torch.stack(path, 1)[0], torch.zeros(1, 4), torch.stack(path, 1)[1]])[None]  # (1, 19, 4)
    idx = torch.tensor([[0, 1, 2, 3], [4, 5, 6, 7], [10, 11, 12, 13], [15, 16, 17, 18]])
    assert float(plant_sim_loss(torque, step, X, idx).detach()) < 1e-24
    assert plant_sim_loss(torque, step, X, idx[:0]).tolist() == [0.0]
    X_off = X + 0.01 * torch.from_numpy(rng.normal(size=X.shape))
    loss = plant_sim_loss(torque, step, X_off, idx)
    (grad,) = torch.autograd.grad(loss.sum(), gain)
    d, eps = torch.zeros_like(gain), 1e-6
    d[0, 2] = eps
    with torch.no_grad():
        up = plant_sim_loss(lambda x: x @ (gain + d).T, step, X_off, idx)
        down = plant_sim_loss(lambda x: x @ (gain - d).T, step, X_off, idx)
    assert float(loss.detach()) > 0 and abs(float((up - down) / (2 * eps)) - float(grad[0, 2])) < 1e-6 * max(
        1.0, abs(float(grad[0, 2]))
    )
