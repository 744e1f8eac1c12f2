"""Plant-level check: finite-difference linearisation of MuJoCo + policy against the analytic map."""

import mujoco
import numpy as np
import pytest
from rollout_fixtures import heldout_record, m2_run, table_plant

from arm_imitation.errors import ConfigError
from arm_imitation.eval.plant_check import PlantCheckConfig, goal_gains, linearise, one_period, plant_check
from arm_imitation.sim.pd import JointPD
from arm_imitation.sim.plant import Plant


def analytic_closed_loop(plant, kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
    """Exact linearisation at the goal of one ZOH period of tau = −Kp e − Kd qd on the table arm.

    MuJoCo's implicitfast integrator per substep h: (M + hD) a = tau − D v, v' = v + h a, q' = q + h v'
    (gravity has no in-plane component; Coriolis is quadratic in v and M(q)'s derivative multiplies the
    zero equilibrium force, so both drop out of the linearisation).
    """
    m, d = plant.model, mujoco.MjData(plant.model)
    d.qpos[:] = plant.q_goal
    mujoco.mj_forward(m, d)
    M = np.zeros((2, 2))
    mujoco.mj_fullM(m, d, M)  # MuJoCo 4 argument order
    h, D = m.opt.timestep, np.diag(m.dof_damping)
    W = np.linalg.inv(M + h * D)
    I2 = np.eye(2)
    Phi = np.block([[I2, h * (I2 - h * W @ D)], [np.zeros((2, 2)), I2 - h * W @ D]])
    Gamma = np.vstack([h * h * W, h * W])
    K = -np.hstack([kp, kd])
    S = sum(np.linalg.matrix_power(Phi, j) for j in range(plant.substeps))
    return np.linalg.matrix_power(Phi, plant.substeps) + S @ Gamma @ K


@pytest.mark.parametrize(
    "kp, kd",
    [
        (np.diag([2.0, 1.0]), np.diag([0.3, 0.1])),
        (np.array([[1.5, 0.4], [0.2, 0.8]]), np.array([[0.2, 0.05], [0.0, 0.1]])),
    ],
)
def test_fd_linearisation_matches_analytic_map(kp, kd):
    plant = table_plant()
    pd = JointPD(plant.q_goal, kp, kd)
    A = analytic_closed_loop(plant, kp, kd)
    J, F0 = linearise(plant, pd, np.r_[plant.q_goal, 0.0, 0.0])
    np.testing.assert_allclose(J, A, rtol=0, atol=2e-8)
    np.testing.assert_array_equal(F0, np.r_[plant.q_goal, 0.0, 0.0])  # the goal is an exact equilibrium
    out = plant_check(plant, pd)
    rho = np.max(np.abs(np.linalg.eigvals(A)))
    assert out["rho_plant"] == pytest.approx(rho, abs=1e-8) and rho < 1 and out["passed"]
    assert out["goal_drift_mm"] == 0.0 and out["equilibrium_offset_mm"] == pytest.approx(0.0, abs=1e-9)
    assert out["rho_model"] is None
    np.testing.assert_allclose(out["goal_stiffness"], kp, atol=1e-8)  # −∂τ/∂q of τ = −Kp e − Kd q̇
    np.testing.assert_allclose(out["goal_damping"], kd, atol=1e-8)


def test_zero_and_destabilising_feedback():
    plant = table_plant()
    free = plant_check(plant, JointPD(plant.q_goal, 0.0, 0.0))
    assert free["rho_plant"] == pytest.approx(1.0, abs=1e-8)  # positions integrate: eigenvalue 1
    bad = plant_check(plant, JointPD(plant.q_goal, -1.0, 0.2))  # negative stiffness pushes away
    assert bad["rho_plant"] > 1.01 and not bad["passed"]


def test_equilibrium_offset_of_a_biased_controller():
    """tau = u0 − Kp (q − q*) − Kd qd on the gravity-free arm rests at q* + Kp⁻¹ u0."""
    plant = table_plant()
    kp, u0 = np.diag([4.0, 2.0]), np.array([0.02, -0.01])
    out = plant_check(plant, JointPD(plant.q_goal, kp, 0.5, u0=u0))
    q_eq = plant.q_goal + np.linalg.solve(kp, u0)
    np.testing.assert_allclose(out["equilibrium"], np.r_[q_eq, 0.0, 0.0], atol=1e-9)
    expected_mm = 1e3 * np.linalg.norm(plant.kin.fk(q_eq) - plant.goal_xy)
    assert out["equilibrium_offset_mm"] == pytest.approx(expected_mm, rel=1e-6)
    assert out["goal_drift_mm"] > 0


def test_goal_gains_of_the_computed_torque_regulator():
    """On the table (no in-plane gravity) τ = M(q) a + c(q, q̇) with a = kp (q* − q) − kd q̇ has
    −∂τ/∂q = M(q*) kp and −∂τ/∂q̇ = M(q*) kd − D at (q*, 0): a(q*, 0) = 0, and c is quadratic in q̇
    but for the joint damping D q̇ it cancels."""
    from arm_imitation.learn.handover import GoalRegulator

    plant = table_plant()
    stiffness, damping = goal_gains(GoalRegulator(plant.rigid_arm(), plant.q_goal, 100.0, 20.0), plant.q_goal)
    d = mujoco.MjData(plant.model)
    d.qpos[:] = plant.q_goal
    mujoco.mj_forward(plant.model, d)
    M = np.zeros((2, 2))
    mujoco.mj_fullM(plant.model, d, M)
    np.testing.assert_allclose(stiffness, 100.0 * M, rtol=1e-6)
    np.testing.assert_allclose(damping, 20.0 * M - np.diag(plant.model.dof_damping), rtol=1e-6)


def test_real_checkpoint_plant_check():
    from arm_imitation.learn.deploy import load_policy

    rec = heldout_record()
    plant = Plant.from_demo(rec.mjcf_xml, rec.metadata)
    policy = load_policy(m2_run())
    out = plant_check(plant, policy)
    assert out["rho_model"] == policy.certificate["spectral_radius"] and out["rho_model"] < 1
    J = np.array(out["jacobian"])
    J5, _ = linearise(plant, policy, np.r_[plant.q_goal, 0.0, 0.0], h=1e-5)
    np.testing.assert_allclose(J, J5, atol=1e-5)  # step-size independent: a genuine derivative
    assert out["passed"] == (out["rho_plant"] < 1) and np.isfinite(out["rho_plant"])
    x = np.r_[plant.q_goal, 0.0, 0.0]
    F = one_period(plant, policy, np.vstack([x, x]))
    np.testing.assert_array_equal(F[0], F[1])
    with pytest.raises(ConfigError):
        PlantCheckConfig(h=0.0)
