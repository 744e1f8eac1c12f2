"""Every MJCF file in models/ compiles and steps with no MuJoCo warning; parameters as documented."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from arm_imitation.sim.arm import ArmConfig, capsule_inertia, capsule_mass
from arm_imitation.sim.plant import Plant

MODELS = Path(__file__).resolve().parents[1] / "models" / "two_link_arm"
GRAVITY = {"two_link_arm.xml": (0, 0, -9.81), "scene.xml": (0, -9.81, 0), "scene_table.xml": (0, 0, -9.81)}


def _assert_no_warnings(data):
    counts = [data.warning[i].number for i in range(len(data.warning))]
    assert counts == [0] * len(counts), counts


@pytest.mark.parametrize("name", sorted(GRAVITY))
def test_model_compiles_and_steps_without_warnings(name):
    model = mujoco.MjModel.from_xml_path(str(MODELS / name))
    np.testing.assert_allclose(model.opt.gravity, GRAVITY[name])
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for _ in range(100):  # 2 s of random in-range torques, then 2 s of free fall / drift
        data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data, nstep=10)
    data.ctrl[:] = 0
    mujoco.mj_step(model, data, nstep=1000)
    _assert_no_warnings(data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))


def test_capsule_mass_and_inertia_match_mujoco():
    cfg = ArmConfig()
    arm = Plant.build(cfg)
    for i, body in enumerate(("upper_arm", "forearm")):
        b = arm.model.body(body)
        assert b.mass[0] == pytest.approx(capsule_mass(cfg.link_radii[i], cfg.link_lengths[i], 1800.0), rel=1e-12)
        axial, across = capsule_inertia(b.mass[0], cfg.link_radii[i], cfg.link_lengths[i])
        np.testing.assert_allclose(sorted(b.inertia), sorted([axial, across, across]), rtol=1e-9)
        np.testing.assert_allclose(b.ipos, [cfg.link_lengths[i] / 2, 0, 0], atol=1e-15)


def test_static_files_match_the_default_config():
    static = mujoco.MjModel.from_xml_path(str(MODELS / "scene.xml"))
    built = Plant.build(ArmConfig()).model
    np.testing.assert_allclose(static.body_mass, built.body_mass, rtol=1e-3)
    for field in ("body_pos", "dof_damping", "jnt_range", "actuator_ctrlrange", "site_pos", "opt.gravity"):
        obj_s, obj_b = static, built
        for part in field.split("."):
            obj_s, obj_b = getattr(obj_s, part), getattr(obj_b, part)
        np.testing.assert_allclose(obj_s, obj_b, err_msg=field)
    assert static.opt.timestep == built.opt.timestep


def test_readme_states_the_parameters():
    text = (MODELS / "README.md").read_text()
    cfg = ArmConfig()
    arm = Plant.build(cfg)
    for value in ("0.30", "0.25", "0.025", "0.020", "1800", "0.05", "8", "3", "0.002", "-9.81"):
        assert value in text, value
    for i, body in enumerate(("upper_arm", "forearm")):
        assert f"{arm.model.body(body).mass[0]:.4f}" in text
        assert f"{capsule_inertia(cfg.masses[i], cfg.link_radii[i], cfg.link_lengths[i])[1]:.4e}" in text
