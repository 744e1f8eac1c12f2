"""The plant a rollout runs on, rebuilt from a demonstration, and a reference PD policy.

``plant_from_demo(mjcf_xml, metadata)`` compiles the exact MJCF attached to a demo file and checks
it against the file's metadata (timestep, control period, torque limits, kinematics), so a rollout
uses exactly the plant the demos came from. ``scaled_model`` makes the model-mismatch variants.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np

from arm_imitation.errors import ConfigError
from arm_imitation.task.kinematics import TwoLinkKinematics

EE_SITE, ELBOW_BODY = "end_effector", "forearm"
LINK_BODIES = ("upper_arm", "forearm")


class TorquePolicy(Protocol):
    """What the engine needs: batched torque (B, 2) N·m from q (B, 2) rad and qd (B, 2) rad/s."""

    def act(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class ArmPlant:
    """The compiled arm a rollout runs on, as the demonstrations recorded it.

    model: nominal ``MjModel`` compiled from ``xml``; control_period (s); substeps: physics steps per
    control period; q_goal (2,) rad; goal_xy (2,) m; torque_limits (2,) N·m; kin: link lengths.
    """

    xml: str
    model: mujoco.MjModel = field(repr=False)
    control_period: float
    substeps: int
    q_goal: np.ndarray
    goal_xy: np.ndarray
    torque_limits: np.ndarray
    kin: TwoLinkKinematics
    variant: str = ""

    def ee(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (..., 2) m and velocity (..., 2) m/s from q, qd (..., 2)."""
        return self.kin.fk(q), self.kin.task_velocity(q, qd)


def _check_kinematics(model: mujoco.MjModel, kin: TwoLinkKinematics) -> None:
    """Refuse an MJCF whose end-effector site is not the planar 2-link FK of ``kin`` (base at origin)."""
    data = mujoco.MjData(model)
    site = model.site(EE_SITE).id
    for q in np.random.default_rng(0).uniform(-2.5, 2.5, size=(8, 2)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        if not np.allclose(data.site_xpos[site, :2], kin.fk(q), rtol=0, atol=1e-12):
            raise ConfigError(
                f"the MJCF's end effector is not planar 2-link kinematics with links "
                f"{kin.l1}, {kin.l2} m at the origin (q = {q.tolist()})"
            )


def plant_from_demo(mjcf_xml: str, metadata: dict) -> ArmPlant:
    """Build the plant from a demo's attached MJCF and metadata (control_period, physics_timestep,
    q_goal, goal_xy, torque_limits, variant). ConfigError if they disagree with the compiled model."""
    try:
        model = mujoco.MjModel.from_xml_string(mjcf_xml)
        period, dt = float(metadata["control_period"]), float(metadata["physics_timestep"])
        q_goal, goal = np.asarray(metadata["q_goal"], float), np.asarray(metadata["goal_xy"], float)
        limits = np.asarray(metadata["torque_limits"], float)
    except KeyError as exc:
        raise ConfigError(f"demo metadata lacks {exc.args[0]!r}; has {sorted(metadata)}") from None
    except ValueError as exc:
        raise ConfigError(f"demo MJCF does not compile: {exc}") from None
    if model.nq != 2 or model.nu != 2 or abs(model.opt.timestep - dt) > 1e-12:
        raise ConfigError(
            f"demo MJCF must have 2 joints, 2 motors and timestep {dt} s "
            f"(has nq={model.nq}, nu={model.nu}, timestep={model.opt.timestep})"
        )
    substeps = int(round(period / dt))
    if substeps < 1 or abs(substeps * dt - period) > 1e-9:
        raise ConfigError(f"control_period {period} s is not a whole multiple of the timestep {dt} s")
    if not np.allclose(np.abs(model.actuator_ctrlrange[:, 1]), limits, rtol=0, atol=1e-12):
        raise ConfigError(
            f"metadata torque_limits {limits.tolist()} differ from the MJCF ctrlrange "
            f"{model.actuator_ctrlrange.tolist()}"
        )
    kin = TwoLinkKinematics(
        float(np.linalg.norm(model.body(ELBOW_BODY).pos)), float(np.linalg.norm(model.site(EE_SITE).pos))
    )
    _check_kinematics(model, kin)
    return ArmPlant(mjcf_xml, model, period, substeps, q_goal, goal, limits, kin, str(metadata.get("variant", "")))


class JointPD:
    """Reference state-feedback controller with the policy interface (also a test fixture):
    tau = u0 − Kp (q − q_goal) − Kd qd; Kp, Kd (2, 2) N·m/rad, N·m·s/rad; u0 (2,) N·m."""

    method = "pd"

    def __init__(self, q_goal, kp, kd, u0=(0.0, 0.0)) -> None:
        self.q_goal = np.asarray(q_goal, float)
        self.kp, self.kd = np.atleast_2d(np.asarray(kp, float)), np.atleast_2d(np.asarray(kd, float))
        self.u0 = np.asarray(u0, float)
        if self.kp.shape == (1, 1):
            self.kp = self.kp[0, 0] * np.eye(2)
        if self.kd.shape == (1, 1):
            self.kd = self.kd[0, 0] * np.eye(2)

    def state(self, q, qd) -> np.ndarray:
        """[q − q_goal, qd] (B, 4)."""
        return np.concatenate([np.atleast_2d(q) - self.q_goal, np.atleast_2d(qd)], axis=-1)

    def act(self, q, qd) -> np.ndarray:
        """Torque (B, 2) N·m, computed element-wise per row (no BLAS): row results never depend on B."""
        e, qd = np.atleast_2d(q) - self.q_goal, np.atleast_2d(qd)
        kp, kd = self.kp, self.kd
        return self.u0 - (e[:, :1] * kp[:, 0] + e[:, 1:] * kp[:, 1]) - (qd[:, :1] * kd[:, 0] + qd[:, 1:] * kd[:, 1])


def scaled_model(
    model: mujoco.MjModel, mass_scale: float, damping_scale: float, bodies: tuple[str, ...] = LINK_BODIES
) -> mujoco.MjModel:
    """A copy of ``model`` with the links' masses and inertias x ``mass_scale`` (same geometry, scaled
    density) and every joint damping x ``damping_scale``; derived constants recomputed (mj_setConst)."""
    if not (mass_scale > 0 and damping_scale >= 0 and np.isfinite(mass_scale) and np.isfinite(damping_scale)):
        raise ConfigError(f"mass_scale must be > 0 and damping_scale >= 0, got {mass_scale}, {damping_scale}")
    out = copy.copy(model)
    for name in bodies:
        b = out.body(name).id
        out.body_mass[b] *= mass_scale
        out.body_inertia[b] *= mass_scale
    out.dof_damping[:] *= damping_scale
    mujoco.mj_setConst(out, mujoco.MjData(out))
    return out
