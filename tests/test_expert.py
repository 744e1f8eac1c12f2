"""Computed-torque expert in MuJoCo: law, tracking on real LASA paths, ZOH, saturation, warnings."""

import mujoco
import numpy as np
import pytest

from arm_imitation.errors import ConfigError, SimulationError, TorqueSaturationError
from arm_imitation.sim.arm import ArmConfig
from arm_imitation.sim.expert import ComputedTorqueExpert, ExpertConfig, run_episode
from arm_imitation.sim.plant import Plant
from arm_imitation.task.lasa import SHAPES, load_shape
from arm_imitation.task.reference import RetimedPath, hold_reference, sample_path
from arm_imitation.task.workspace import WorkspaceMap

WMAP = WorkspaceMap()


@pytest.fixture(scope="module")
def arm():
    return Plant.build(ArmConfig())


def _reference(arm, shape, k=0, period=0.05):
    demo = load_shape(shape).demos[k]
    path = RetimedPath(demo.t, WMAP.to_workspace(demo.pos), 0.5)
    return sample_path(path, arm.kin, period, 1.0)


def test_inverse_dynamics_equals_mass_matrix_plus_bias(arm):
    expert = ComputedTorqueExpert(arm)
    rng = np.random.default_rng(0)
    data = mujoco.MjData(arm.model)
    mass = np.zeros((2, 2))
    for _ in range(10):
        q, qd, qacc = rng.uniform([-2, 0.3], [2, 2.8]), rng.normal(0, 1, 2), rng.normal(0, 5, 2)
        data.qpos[:], data.qvel[:] = q, qd
        mujoco.mj_forward(arm.model, data)
        mujoco.mj_fullM(arm.model, data, mass)  # MuJoCo 4 argument order
        expected = mass @ qacc + data.qfrc_bias - data.qfrc_passive
        np.testing.assert_allclose(expert.torque(q, qd, qacc), expected, atol=1e-10)


@pytest.mark.parametrize("shape", SHAPES)
def test_expert_tracks_every_shape_within_a_millimetre(arm, shape):
    ref = _reference(arm, shape)
    ep = run_episode(ComputedTorqueExpert(arm), ref, ref.q[0])
    assert ep.rms_error < 1e-3 and ep.final_error < 1e-3
    assert ep.saturated_steps == 0 and np.all(ep.peak_ratio < 1)
    goal = np.array(WMAP.goal)
    settled = ep.ee[-20:]  # the last second: at rest at the goal under the constant holding torque
    assert np.abs(settled - goal).max() < 1e-4 and np.abs(ep.qd[-20:]).max() < 5e-3
    assert np.abs(ep.qd[-1]).max() < 1e-5 and np.ptp(ep.tau[-10:], axis=0).max() < 1e-3


def test_table_variant_tracks_too():
    arm = Plant.build(ArmConfig(variant="table"))
    ref = _reference(arm, "Zshape", 3)
    ep = run_episode(ComputedTorqueExpert(arm), ref, ref.q[0])
    assert ep.rms_error < 1e-3 and np.abs(ep.tau[-1]).max() < 1e-6  # no holding torque needed


def test_recorded_pairs_are_measured_state_and_applied_torque(arm):
    ref = _reference(arm, "Line")
    expert = ComputedTorqueExpert(arm)
    noise = np.random.default_rng(1).normal(0, 0.2, (len(ref) - 1, 2))
    ep = run_episode(expert, ref, ref.q[0], noise=noise)
    np.testing.assert_allclose(ep.tau, ep.tau_expert + noise, atol=1e-15)  # nothing clipped here
    assert ep.clipped_steps == 0
    np.testing.assert_array_equal(ep.q[0], ref.q[0])
    data = arm.new_data(ep.q[0])  # replay the recorded torques open loop: same measured states
    for k in range(len(ep.t)):
        np.testing.assert_array_equal(data.qpos, ep.q[k])
        np.testing.assert_array_equal(data.qvel, ep.qd[k])
        np.testing.assert_allclose(ep.ee[k], arm.kin.fk(ep.q[k]), atol=1e-12)
        data.ctrl[:] = ep.tau[k]
        mujoco.mj_step(arm.model, data, nstep=expert.substeps)


def test_episodes_are_deterministic(arm):
    ref = _reference(arm, "Spoon")
    a = run_episode(ComputedTorqueExpert(arm), ref, ref.q[0])
    b = run_episode(ComputedTorqueExpert(arm), ref, ref.q[0])
    for field in ("q", "qd", "tau", "tau_expert", "ee"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_goal_regulation_converges_from_an_offset(arm):
    kin = arm.kin
    goal = np.array(WMAP.goal)
    ref = hold_reference(goal, kin, 0.05, 2.0)
    ep = run_episode(ComputedTorqueExpert(arm), ref, kin.ik(goal + [0.01, -0.01]))
    assert np.linalg.norm(ep.ee[0] - goal) == pytest.approx(np.sqrt(2) * 0.01)
    assert ep.final_error < 1e-4


def test_saturation_is_clipped_and_reported_or_raised():
    weak = Plant.build(ArmConfig(torque_limits=(2.0, 0.5)))
    ref = _reference(weak, "Angle")
    ep = run_episode(ComputedTorqueExpert(weak), ref, ref.q[0])
    assert ep.saturated_steps > 0 and ep.peak_ratio.max() > 1
    assert np.all(np.abs(ep.tau) <= [2.0, 0.5]) and np.all(np.abs(ep.tau_expert) <= [2.0, 0.5])
    with pytest.raises(TorqueSaturationError, match="exceeds limits"):
        run_episode(ComputedTorqueExpert(weak, ExpertConfig(on_saturation="raise")), ref, ref.q[0])


def test_noise_is_clipped_to_the_limits(arm):
    ref = _reference(arm, "Line")
    noise = np.full((len(ref) - 1, 2), 50.0)
    ep = run_episode(ComputedTorqueExpert(arm), ref, ref.q[0], noise=noise)
    np.testing.assert_array_equal(ep.tau, np.tile([8.0, 3.0], (len(ep.t), 1)))
    assert ep.clipped_steps == len(ep.t)


def test_nan_torque_raises_simulation_error(arm):
    ref = _reference(arm, "Line")
    noise = np.zeros((len(ref) - 1, 2))
    noise[5] = np.nan
    with pytest.raises(SimulationError, match="control step 5"):
        run_episode(ComputedTorqueExpert(arm), ref, ref.q[0], noise=noise)


def test_bad_config(arm):
    with pytest.raises(ConfigError, match="whole multiple"):
        ComputedTorqueExpert(arm, ExpertConfig(control_period=0.0501))
    with pytest.raises(ConfigError, match="clip"):
        ExpertConfig(on_saturation="ignore")
    with pytest.raises(ConfigError, match="kp"):
        ExpertConfig(kp=-1.0)
    ref = _reference(arm, "Line")
    with pytest.raises(ConfigError, match="noise must have shape"):
        run_episode(ComputedTorqueExpert(arm), ref, ref.q[0], noise=np.zeros((3, 2)))
