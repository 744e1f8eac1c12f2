"""The arm as a dm_control ``Physics``: named readouts of the two-link arm writing in its plane.

Built from a :class:`~arm_imitation.sim.plant.Plant` (the exact MJCF of a recorded demo, or of an
:class:`~arm_imitation.sim.arm.ArmConfig`), optionally on another model of the same layout (the
mismatch scenarios' scaled arms). Positions are in the arm plane (world x-y), metres; angles rad.
"""

from __future__ import annotations

import copy
import os

import mujoco
import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")  # dm_control probes a GL backend on import; stay headless
try:
    from dm_control.mujoco import Physics
    from dm_control.mujoco.wrapper import MjModel
except ImportError as exc:  # an optional dependency
    raise ImportError("arm_imitation.env needs dm_control: pip install -e '.[env]'") from exc

from arm_imitation.sim.arm import EE_SITE, LINK_BODIES
from arm_imitation.sim.plant import Plant


class ArmPhysics(Physics):
    """dm_control ``Physics`` of the two-link arm with its goal ``goal_xy`` (2,) m."""

    goal_xy: np.ndarray = np.zeros(2)

    @classmethod
    def from_plant(cls, plant: Plant, model: mujoco.MjModel | None = None) -> ArmPhysics:
        """Physics of ``plant`` (or of ``model``, a variant of the plant's model with the same layout)."""
        physics = cls.from_model(MjModel(copy.copy(plant.model if model is None else model)))
        physics.goal_xy = np.array(plant.goal_xy, dtype=np.float64)
        return physics

    def copy(self, share_model: bool = False) -> ArmPhysics:
        """A copy of the state (and model unless ``share_model``), goal included."""
        new = super().copy(share_model)
        new.goal_xy = self.goal_xy.copy()
        return new

    def joint_angles(self) -> np.ndarray:
        """q (2,) rad: shoulder, elbow."""
        return self.data.qpos.copy()

    def joint_velocities(self) -> np.ndarray:
        """q̇ (2,) rad/s."""
        return self.data.qvel.copy()

    def end_effector(self) -> np.ndarray:
        """End-effector position (2,) m in the arm plane (MuJoCo's site, current after every step)."""
        return self.named.data.site_xpos[EE_SITE, :2].copy()

    def end_effector_velocity(self) -> np.ndarray:
        """End-effector velocity (2,) m/s: the site Jacobian times q̇."""
        jac = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model.ptr, self.data.ptr, jac, None, self.model.name2id(EE_SITE, "site"))
        return (jac @ self.data.qvel)[:2]

    def goal(self) -> np.ndarray:
        """The end-effector goal (2,) m (where every demonstration ends)."""
        return self.goal_xy.copy()

    def to_goal(self) -> np.ndarray:
        """Goal minus end effector (2,) m."""
        return self.goal_xy - self.end_effector()

    def link_frames(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{link body: (position (3,) m, quaternion (4,) w x y z)}, world frame."""
        return {b: (self.named.data.xpos[b].copy(), self.named.data.xquat[b].copy()) for b in LINK_BODIES}
