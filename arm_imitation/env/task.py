"""The writing task: from a scenario's start, write the demonstrated shape and come to rest at the goal.

One :class:`EpisodeSpec` is one rollout of an evaluation scenario (nominal, perturbed start, push,
model mismatch), built by :func:`arm_imitation.env.suite.load` from the same seeded draws as
``rollout-policy``. Episode timing is the engine's: sample k is the state at t = k·T before action
k; an episode has ``n_steps`` samples (the demo's T plus the scenario's extra time), so
``n_steps − 1`` actions, and ends with discount 1 (a time limit, not a failure).

Actions: torques (2,) N·m, clipped to the actuator limits and held for one control period. A push
is a world-frame force on a link's centre of mass during its control periods.

Observations (all float64): ``joint_angles`` (2,) rad, ``joint_velocities`` (2,) rad/s,
``end_effector`` (2,) m, ``end_effector_velocity`` (2,) m/s, ``reference`` (2,) m (the demo's
end-effector point at this sample; its last point once the demo is over), ``to_goal`` (2,) m.

Reward in [0, 1] after each action: 1 while the end effector is within ``tol_mm`` (5 mm) of the
reference point, falling as a Gaussian to 0.1 at a further ``margin_mm`` (20 mm)
(``dm_control.utils.rewards.tolerance``).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np
from dm_control.rl import control
from dm_control.utils import rewards
from dm_env import specs

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.sim.engine import Push


@dataclass(frozen=True)
class EpisodeSpec:
    """One rollout: name, scenario, start q0 (2,) rad and qd0 (2,) rad/s, push or None, n_steps
    samples, reference end-effector path (T, 2) m, reward tolerance and margin (mm)."""

    name: str
    scenario: str
    q0: np.ndarray
    qd0: np.ndarray
    push: Push | None
    n_steps: int
    reference: np.ndarray
    tol_mm: float = 5.0
    margin_mm: float = 20.0

    def __post_init__(self) -> None:
        if self.n_steps < 2 or np.shape(self.reference)[1:] != (2,) or not len(self.reference):
            raise ConfigError(f"an episode needs n_steps >= 2 and a (T, 2) reference, got {self.n_steps}")


class WriteShape(control.Task):
    """The dm_control task of one :class:`EpisodeSpec` (see the module docstring)."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.spec = spec
        self.step_index = 0

    def initialize_episode(self, physics) -> None:
        """Start state of the spec, no external force, sample 0."""
        physics.data.qpos[:] = self.spec.q0
        physics.data.qvel[:] = self.spec.qd0
        physics.data.xfrc_applied[:] = 0.0
        self.step_index = 0

    def action_spec(self, physics) -> specs.BoundedArray:
        """Torques (2,) N·m within the actuators' ctrlrange."""
        lo, hi = physics.model.actuator_ctrlrange.T
        return specs.BoundedArray((physics.model.nu,), np.float64, lo, hi, name="torque")

    def before_step(self, action, physics) -> None:
        """Clip the torque to the limits, set the push force of this control period, apply."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (physics.model.nu,) or not np.all(np.isfinite(action)):
            raise DataShapeError(f"action must be {physics.model.nu} finite torques (N·m), got {action!r}")
        lo, hi = physics.model.actuator_ctrlrange.T
        physics.set_control(np.clip(action, lo, hi))
        physics.data.xfrc_applied[:] = 0.0
        push, k = self.spec.push, self.step_index
        if push is not None and push.start_step <= k < push.start_step + push.n_steps:
            physics.named.data.xfrc_applied[push.body, :3] = push.force

    def after_step(self, physics) -> None:
        self.step_index += 1

    def reference(self) -> np.ndarray:
        """The demo's end-effector point (2,) m at the current sample (its last point after the demo)."""
        return self.spec.reference[min(self.step_index, len(self.spec.reference) - 1)].copy()

    def get_observation(self, physics) -> collections.OrderedDict:
        """The observations of the module docstring."""
        return collections.OrderedDict(
            joint_angles=physics.joint_angles(),
            joint_velocities=physics.joint_velocities(),
            end_effector=physics.end_effector(),
            end_effector_velocity=physics.end_effector_velocity(),
            reference=self.reference(),
            to_goal=physics.to_goal(),
        )

    def get_reward(self, physics) -> float:
        """1 within tol_mm of the reference point, Gaussian to 0.1 at tol_mm + margin_mm."""
        dist_mm = 1e3 * float(np.linalg.norm(physics.end_effector() - self.reference()))
        return float(rewards.tolerance(dist_mm, bounds=(0.0, self.spec.tol_mm), margin=self.spec.margin_mm))

    def get_termination(self, physics) -> float | None:
        """Discount 1 at the last sample (time limit), else None."""
        return 1.0 if self.step_index >= self.spec.n_steps - 1 else None
