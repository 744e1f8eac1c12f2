"""The plant: one compiled two-link arm with its control facts, used by recording, training and rollout.

In the style of dm_control's ``Physics``, :class:`Plant` gives named access to the model (sites,
link bodies), the end-effector forward kinematics, the task map of the learner's task-space state,
and the facts every stage must agree on (control period, goal, torque limits, variant). It is built
either from an :class:`~arm_imitation.sim.arm.ArmConfig` (``Plant.build``, when recording) or from
the exact MJCF and metadata attached to a demo file (``Plant.from_demo``, when training or rolling
out), which is checked against the compiled model. ``scaled_model`` makes the mismatch variants.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np

from arm_imitation.errors import ConfigError
from arm_imitation.sim.arm import EE_SITE, LINK_BODIES, ArmConfig, build_xml
from arm_imitation.task.dynamics import RigidArm
from arm_imitation.task.kinematics import TwoLinkKinematics
from arm_imitation.task.state import fit_task_map

ELBOW_BODY = LINK_BODIES[1]


class TorquePolicy(Protocol):
    """What the engine needs: batched torque (B, 2) N·m from q (B, 2) rad and qd (B, 2) rad/s. A
    policy with per-rollout state also offers ``act_rows(rows, q, qd)``: the engine then passes the
    batch indices (n,) of the live rows beside their states."""

    def act(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Plant:
    """The compiled arm and its control facts.

    model: nominal ``MjModel`` compiled from ``xml``; control_period (s); substeps: physics steps per
    control period; q_goal (2,) rad; goal_xy (2,) m; torque_limits (2,) N·m; kin: link lengths;
    variant: "vertical" | "table" (or "" when unknown).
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

    @classmethod
    def build(
        cls, config: ArmConfig | None = None, control_period: float = 0.05, goal_xy=(0.30, 0.15), xml: str | None = None
    ) -> Plant:
        """The arm of ``config`` (MJCF built from it unless ``xml``, made by :func:`build_xml`, is given)
        controlled every ``control_period`` s towards the end-effector goal ``goal_xy`` (2,) m."""
        config = ArmConfig() if config is None else config
        xml = build_xml(config) if xml is None else xml
        model = mujoco.MjModel.from_xml_string(xml)
        kin = config.kinematics()
        goal = np.asarray(goal_xy, dtype=np.float64)
        return cls(
            xml,
            model,
            float(control_period),
            _substeps(control_period, model.opt.timestep),
            kin.ik(goal),
            goal,
            np.abs(model.actuator_ctrlrange[:, 1]).copy(),
            kin,
            config.variant,
        )

    @classmethod
    def from_demo(cls, mjcf_xml: str, metadata: dict) -> Plant:
        """The plant of a demo's attached MJCF and metadata (control_period, physics_timestep, q_goal,
        goal_xy, torque_limits, variant); ConfigError if they disagree with the compiled model."""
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
        if not np.allclose(np.abs(model.actuator_ctrlrange[:, 1]), limits, rtol=0, atol=1e-12):
            raise ConfigError(
                f"metadata torque_limits {limits.tolist()} differ from the MJCF ctrlrange "
                f"{model.actuator_ctrlrange.tolist()}"
            )
        kin = TwoLinkKinematics(
            float(np.linalg.norm(model.body(ELBOW_BODY).pos)), float(np.linalg.norm(model.site(EE_SITE).pos))
        )
        _check_kinematics(model, kin)
        variant = str(metadata.get("variant", ""))
        return cls(mjcf_xml, model, period, _substeps(period, dt), q_goal, goal, limits, kin, variant)

    def site_id(self, name: str = EE_SITE) -> int:
        """Index of site ``name`` (ConfigError listing the sites)."""
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, name)
        if i < 0:
            raise ConfigError(f"no site {name!r}; sites: {[self.model.site(j).name for j in range(self.model.nsite)]}")
        return i

    def new_data(self, q: np.ndarray, qd: np.ndarray | None = None) -> mujoco.MjData:
        """Fresh ``MjData`` at joint angles ``q`` (2,) rad and rates ``qd`` (2,) rad/s, forward-computed."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = q
        data.qvel[:] = 0.0 if qd is None else qd
        mujoco.mj_forward(self.model, data)
        return data

    def site_xy(self, data: mujoco.MjData, name: str = EE_SITE) -> np.ndarray:
        """(x, y) (2,) m of site ``name`` in the arm plane (the world x-y plane) at ``data.qpos``.

        Runs ``mj_kinematics`` first: after ``mj_step`` the stored ``site_xpos`` still belongs to the
        start of the last physics step, not to the current ``qpos``.
        """
        mujoco.mj_kinematics(self.model, data)
        return data.site_xpos[self.site_id(name), :2].copy()

    def link_frames(self, data: mujoco.MjData) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{link body: (position (3,) m, quaternion (4,) w x y z)} at ``data.qpos`` (world frame)."""
        mujoco.mj_kinematics(self.model, data)
        return {
            b: (data.xpos[self.model.body(b).id].copy(), data.xquat[self.model.body(b).id].copy()) for b in LINK_BODIES
        }

    def ee(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (..., 2) m and velocity (..., 2) m/s from q, qd (..., 2) (analytic FK)."""
        return self.kin.fk(q), self.kin.task_velocity(q, qd)

    def task_map(self, n_samples: int = 64) -> np.ndarray:
        """C (5, 2) of :func:`~arm_imitation.task.state.fit_task_map` from MuJoCo's own kinematics of the
        end-effector site at seeded random joint angles (any base offset, rotation or reflection)."""
        data = mujoco.MjData(self.model)
        site = self.site_id()
        q = np.random.default_rng(0).uniform(-np.pi, np.pi, size=(n_samples, 2))
        ee = np.empty((n_samples, 2))
        for i, qi in enumerate(q):
            data.qpos[:] = qi
            mujoco.mj_kinematics(self.model, data)
            ee[i] = data.site_xpos[site, :2]
        return fit_task_map(q, ee)

    def rigid_arm(self) -> RigidArm:
        """The closed-form dynamics of the compiled nominal model (:func:`rigid_arm`)."""
        return rigid_arm(self.model)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the model's joints, in qpos order."""
        return tuple(self.model.joint(j).name for j in range(self.model.njnt))


def _substeps(period: float, dt: float) -> int:
    substeps = int(round(period / dt))
    if substeps < 1 or abs(substeps * dt - period) > 1e-9:
        raise ConfigError(f"control_period {period} s is not a whole multiple of the timestep {dt} s")
    return substeps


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


def rigid_arm(model: mujoco.MjModel) -> RigidArm:
    """The :class:`~arm_imitation.task.dynamics.RigidArm` of a compiled two-link arm: each link's mass,
    centre of mass on its axis, inertia normal to the arm plane, joint damping and in-plane gravity.
    ConfigError for what the closed form does not describe (armature, friction loss, springs, an
    off-axis centre of mass or joint axes not normal to the plane)."""
    links = [model.body(name) for name in LINK_BODIES]
    off_axis = any(abs(b.ipos[1]) > 1e-12 or abs(b.ipos[2]) > 1e-12 for b in links)
    extras = np.abs(np.concatenate([model.dof_armature, model.dof_frictionloss, model.jnt_stiffness])).max()
    axes_ok = np.allclose(model.jnt_axis, [[0, 0, 1]] * model.njnt, atol=1e-12)
    if off_axis or extras > 0 or not axes_ok or model.nv != 2:
        raise ConfigError(
            "the closed-form dynamics needs two hinges about z, centres of mass on the link axes and "
            "no armature, friction loss or joint springs"
        )
    inertia = []
    for b in links:
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, b.iquat)
        rot = rot.reshape(3, 3)
        inertia.append(float((rot @ np.diag(b.inertia) @ rot.T)[2, 2]))
    return RigidArm(
        l1=float(model.body(ELBOW_BODY).pos[0]),
        masses=tuple(float(b.mass[0]) for b in links),
        com=tuple(float(b.ipos[0]) for b in links),
        inertia=tuple(inertia),
        damping=tuple(float(d) for d in model.dof_damping),
        gravity=tuple(float(g) for g in model.opt.gravity[:2]),
    )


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
