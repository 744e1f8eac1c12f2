"""ArmConfig -> MJCF: config applied, gravity variants, warnings surfaced."""

import mujoco
import numpy as np
import pytest

from arm_imitation.errors import ConfigError, SimulationError
from arm_imitation.sim.arm import VARIANTS, ArmConfig, build_xml, capsule_inertia, check_warnings
from arm_imitation.sim.plant import Plant


def test_config_is_applied_to_the_compiled_model():
    cfg = ArmConfig(
        link_lengths=(0.35, 0.2),
        link_radii=(0.03, 0.015),
        link_masses=(2.0, 0.5),
        joint_damping=(0.1, 0.02),
        torque_limits=(10.0, 4.0),
        joint_ranges=((-2.0, 2.0), (0.1, 2.5)),
        timestep=0.001,
    )
    arm = Plant.build(cfg)
    m = arm.model
    np.testing.assert_allclose(m.body("upper_arm").mass, 2.0)
    np.testing.assert_allclose(m.body("forearm").mass, 0.5)
    np.testing.assert_allclose(m.body("forearm").pos, [0.35, 0, 0])
    np.testing.assert_allclose(m.site("end_effector").pos, [0.2, 0, 0])
    np.testing.assert_allclose(m.dof_damping, [0.1, 0.02])
    np.testing.assert_allclose(m.actuator_ctrlrange, [[-10, 10], [-4, 4]])
    np.testing.assert_allclose(m.jnt_range, [[-2, 2], [0.1, 2.5]])
    assert m.opt.timestep == 0.001
    np.testing.assert_allclose(m.geom("forearm").size[0], 0.015)
    assert sorted(m.body("forearm").inertia)[-1] == pytest.approx(capsule_inertia(0.5, 0.015, 0.2)[1])
    q = np.array([0.4, 1.1])
    np.testing.assert_allclose(arm.site_xy(arm.new_data(q)), cfg.kinematics().fk(q), atol=1e-12)


def test_xml_is_exact_and_recompiles_identically():
    cfg = ArmConfig()
    xml = build_xml(cfg)
    assert xml == build_xml(cfg)
    assert 'angle="radian"' in xml
    a, b = Plant.build(cfg), Plant.build(cfg, xml=xml)
    for field in ("body_mass", "body_inertia", "dof_damping", "actuator_ctrlrange", "opt.gravity"):
        x, y = a.model, b.model
        for part in field.split("."):
            x, y = getattr(x, part), getattr(y, part)
        np.testing.assert_array_equal(x, y)


def _gravity_torque(cfg: ArmConfig, q: np.ndarray, g: float = 9.81) -> np.ndarray:
    """Analytic holding torque (2,) N m against gravity -y for point masses at the link centres."""
    (l1, l2), (m1, m2) = cfg.link_lengths, cfg.masses
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    return g * np.array([m1 * l1 / 2 * c1 + m2 * (l1 * c1 + l2 / 2 * c12), m2 * l2 / 2 * c12])


@pytest.mark.parametrize("variant", VARIANTS)
def test_holding_torque_per_gravity_variant(variant):
    cfg = ArmConfig(variant=variant, joint_damping=(0.0, 0.0))
    arm = Plant.build(cfg)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.uniform([-3, 0.05], [3, 2.9])
        data = arm.new_data(q)
        data.qacc[:] = 0.0
        mujoco.mj_inverse(arm.model, data)
        expected = _gravity_torque(cfg, q) if variant == "vertical" else np.zeros(2)
        np.testing.assert_allclose(data.qfrc_inverse, expected, atol=1e-12)


def test_holding_torque_keeps_the_arm_still():
    arm = Plant.build()
    q = np.array([-0.3, 1.8])
    data = arm.new_data(q)
    data.qacc[:] = 0.0
    mujoco.mj_inverse(arm.model, data)
    data.ctrl[:] = data.qfrc_inverse
    mujoco.mj_step(arm.model, data, nstep=500)
    np.testing.assert_allclose(data.qpos, q, atol=1e-9)
    check_warnings(data, "holding")


def test_nan_state_raises_simulation_error():
    arm = Plant.build()
    data = arm.new_data(np.array([0.0, 1.0]))
    data.ctrl[:] = np.nan
    mujoco.mj_step(arm.model, data)
    with pytest.raises(SimulationError, match="BADCTRL"):
        check_warnings(data, "test")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"variant": "wall"}, "vertical"),
        ({"link_lengths": (0.3, -0.1)}, "link_lengths"),
        ({"link_radii": (0.2, 0.02)}, "radii"),
        ({"torque_limits": (8.0,)}, "torque_limits"),
        ({"joint_damping": (-1.0, 0.0)}, "damping"),
        ({"joint_ranges": ((1.0, 0.0), (0.0, 1.0))}, "joint_ranges"),
        ({"timestep": 0.0}, "timestep"),
        ({"link_masses": (1.0, 0.0)}, "link_masses"),
    ],
)
def test_bad_config(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        ArmConfig(**kwargs)


def test_ee_position_is_current_after_stepping():
    arm = Plant.build()
    data = arm.new_data(np.array([0.0, 1.0]))
    data.ctrl[:] = [2.0, 1.0]
    mujoco.mj_step(arm.model, data, nstep=10)
    np.testing.assert_allclose(arm.site_xy(data), arm.kin.fk(data.qpos), atol=1e-12)
