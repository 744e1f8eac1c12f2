"""Observer protocol: how a rollout reports what happens, without knowing who listens.

The rollout engine (rollout.py) calls these hooks; rerun_log.py implements them for the Rerun
viewer. Loops never import rerun: logging is an observer, not woven into the simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class RolloutBatchInfo:
    """Static description of one lock-step batch of B rollouts on one arm.

    Attributes:
        names: (B,) entity-safe rollout names, e.g. "nominal/demo_3", "perturbed/007".
        model_xml: the exact MJCF XML of the simulated arm (geometry is read from it).
        control_period: seconds between policy evaluations.
        goal_xy: (2,) goal end-effector position in metres (arm plane).
        demo_ee: (T, 2) reference end-effector path in metres, for comparison (may be empty).
        torque_limits: (2,) N·m, symmetric actuator limits.
        policy_label: e.g. "m2-coupling" or "bc".
    """

    names: tuple[str, ...]
    model_xml: str
    control_period: float
    goal_xy: np.ndarray
    demo_ee: np.ndarray
    torque_limits: np.ndarray
    policy_label: str
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RolloutStep:
    """State of all B rollouts after control step ``step`` (time ``t`` in seconds).

    Attributes:
        q: (B, 2) joint angles in rad.  qd: (B, 2) joint velocities in rad/s.
        tau: (B, 2) torque applied over the preceding control period, N·m.
        ee: (B, 2) end-effector position in metres.
        xpos: (B, nbody, 3) body positions, xquat: (B, nbody, 4) body quaternions (w, x, y, z).
        lyapunov: (B,) z^T P z of the policy's lifted state, or NaN where the policy has none.
    """

    step: int
    t: float
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    ee: np.ndarray
    xpos: np.ndarray
    xquat: np.ndarray
    lyapunov: np.ndarray


class RolloutObserver(Protocol):
    """Hooks called by the rollout engine, in order: start, step (T times), end."""

    def on_start(self, info: RolloutBatchInfo) -> None: ...

    def on_step(self, step: RolloutStep) -> None: ...

    def on_end(self, scores: list[dict]) -> None: ...
