"""Two-link kinematics: exact round trips, finite-difference Jacobians, agreement with MuJoCo."""

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arm_imitation.errors import ConfigError, UnreachableMappingError
from arm_imitation.sim.arm import ArmConfig
from arm_imitation.sim.plant import Plant
from arm_imitation.task.kinematics import TwoLinkKinematics

KIN = TwoLinkKinematics(0.30, 0.25)
angles = st.floats(-np.pi, np.pi, allow_nan=False)
elbows = st.floats(0.05, np.pi - 0.05, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(q1=angles, q2=elbows)
def test_ik_inverts_fk_on_the_branch(q1, q2):
    q = np.array([q1, q2])
    q_back = KIN.ik(KIN.fk(q))
    np.testing.assert_allclose(np.angle(np.exp(1j * (q_back - q))), 0.0, atol=1e-9)


def test_fk_of_ik_is_identity_over_the_annulus():
    rng = np.random.default_rng(0)
    r = rng.uniform(0.051, 0.549, 2000)
    phi = rng.uniform(-np.pi, np.pi, 2000)
    p = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
    q = KIN.ik(p)
    np.testing.assert_allclose(KIN.fk(q), p, atol=1e-12)
    assert np.all(q[:, 1] >= 0) and np.all(q[:, 1] <= np.pi)
    q_neg = TwoLinkKinematics(0.30, 0.25, elbow_sign=-1).ik(p)
    np.testing.assert_allclose(KIN.fk(q_neg), p, atol=1e-12)
    assert np.all(q_neg[:, 1] <= 0)


def test_jacobian_and_jdot_match_finite_differences():
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(50):
        q, qd = rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2)
        fd = np.stack([(KIN.fk(q + h * e) - KIN.fk(q - h * e)) / (2 * h) for e in np.eye(2)], axis=1)
        np.testing.assert_allclose(KIN.jacobian(q), fd, atol=1e-8)
        jd_fd = (KIN.jacobian(q + h * qd) - KIN.jacobian(q - h * qd)) / (2 * h)
        np.testing.assert_allclose(KIN.jacobian_dot(q, qd), jd_fd, atol=1e-8)


def test_joint_rates_from_task_derivatives_match_differentiated_ik():
    # A smooth task path y(t); qd, qdd through the Jacobian vs finite differences of IK angles.
    t = np.linspace(0, 1, 2001)
    y = np.stack([0.3 + 0.1 * np.sin(2 * t), 0.15 + 0.05 * np.cos(3 * t)], axis=1)
    yd = np.stack([0.2 * np.cos(2 * t), -0.15 * np.sin(3 * t)], axis=1)
    ydd = np.stack([-0.4 * np.sin(2 * t), -0.45 * np.cos(3 * t)], axis=1)
    q = KIN.ik(y)
    qd = KIN.joint_velocities(q, yd)
    qdd = KIN.joint_accelerations(q, qd, ydd)
    dt = t[1] - t[0]
    np.testing.assert_allclose(qd[1:-1], (q[2:] - q[:-2]) / (2 * dt), atol=1e-6)
    np.testing.assert_allclose(qdd[1:-1], (qd[2:] - qd[:-2]) / (2 * dt), atol=1e-5)
    np.testing.assert_allclose(KIN.task_velocity(q, qd), yd, atol=1e-12)


@pytest.mark.parametrize("variant", ["vertical", "table"])
def test_fk_and_jacobian_match_mujoco(variant):
    arm = Plant.build(ArmConfig(variant=variant))
    kin = arm.kin
    rng = np.random.default_rng(2)
    jacp = np.zeros((3, arm.model.nv))
    for _ in range(20):
        q = rng.uniform([-3, 0.05], [3, 2.9])
        data = arm.new_data(q)
        np.testing.assert_allclose(data.site_xpos[arm.site_id()], [*kin.fk(q), 0.0], atol=1e-12)
        mujoco.mj_jacSite(arm.model, data, jacp, None, arm.site_id())
        np.testing.assert_allclose(jacp[:2], kin.jacobian(q), atol=1e-12)


def test_unreachable_point_names_first_offender():
    p = np.array([[0.3, 0.1], [0.7, 0.0], [0.01, 0.0]])
    with pytest.raises(UnreachableMappingError, match=r"point 1 .*outside the reachable annulus"):
        KIN.ik(p)


@pytest.mark.parametrize("kwargs", [{"l1": 0.0}, {"l2": -1.0}, {"l1": float("nan")}, {"elbow_sign": 0}])
def test_bad_kinematics_config(kwargs):
    with pytest.raises(ConfigError):
        TwoLinkKinematics(**kwargs)
