"""Handover supervisor: an M2 policy that hands the arm to a goal regulator when the plant leaves the
model's certified decrease, or when its time is up (a dual-mode controller; docs/method.md, "Handover").

Per rollout, from its first state x_0 the supervisor propagates the model's own closed loop in the
lifted space, ẑ_0 = φ(x_0), ẑ_{t+1} = A_CL ẑ_t, and its Lyapunov value V̂_t = ẑ_tᵀ P ẑ_t (P from the
certificate: P − A_CLᵀ P A_CL = Q ≻ 0, so V̂_t → 0 geometrically). At every control step t it measures
V_t = φ(x_t)ᵀ P φ(x_t) on the arm's state and keeps the M2 torque while

    V_t ≤ κ V̂_{max(t−d, 0)},        V̂_t > η V̂_0        and        t < T_M2,

i.e. while the arm stays within a factor κ of what the certified model promised d control periods
earlier (the arm may trail the model by d periods: a model faster than the arm is not a departure),
the model's own closed loop has not yet arrived (V̂ fallen by η), and M2's time T_M2 (``budget`` times
the shortest training demonstration, in control periods) is not up; optionally also while
V_t ≥ η_arm V̂_0 (the arm itself has not arrived; ``arm_terminal``, off by default). At the first step
where one fails, it hands the rollout over, for good, to the computed-torque goal regulator
:class:`GoalRegulator`,

    τ = M(q) a + c(q, q̇),   a = k_p (q_goal − q) − k_d q̇,

on the nominal arm's closed-form dynamics (:class:`~arm_imitation.task.dynamics.RigidArm`, the model
the computed-torque α already uses). M2 acts for at most T_M2 periods (without a budget: until V̂ has
fallen by η, a time fixed by the start that exceeds a rollout when ρ(A_CL) is near 1), with the
arm's state bounded by V_t ≤ κ V̂_0 meanwhile; from the handover on, the regulator acts (its error
obeys q̃̈ = −k_p q̃ − k_d q̃̇ up to the variation of M and c within a period: locally exponentially
stable on the arm, and tested, not proven, from far away; tests/test_handover.py). The regulator
knows only the goal and the nominal dynamics, never the demonstration. Units: q (B, 2) rad,
qd (B, 2) rad/s, torques N·m.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.settings import option
from arm_imitation.task.dynamics import RigidArm

HANDOVER_REASONS = ("envelope", "model_arrived", "arm_arrived", "budget")
"""Why a row was handed over, in the order the tests are read: V_t > κ V̂_{t−d}; V̂_t ≤ η V̂_0;
V_t < η_arm V̂_0; t ≥ T_M2."""


def handover_label(label: str) -> str:
    """The label of a run's rollouts under the handover supervisor."""
    return f"{label}+handover"


@dataclass(frozen=True)
class HandoverConfig:
    """The supervisor's thresholds and the regulator's gains (see the module docstring)."""

    kappa: float = option(
        3.0, "handover when the arm's V exceeds the model's predicted V̂ by this factor", flag="--handover-kappa"
    )
    terminal: float = option(
        1e-3, "handover once the model's own V̂ has fallen below this fraction of V̂_0", flag="--handover-terminal"
    )
    arm_terminal: float = option(
        0.0, "handover once the arm's own V has fallen below this fraction of V̂_0 (0: off)", flag="--handover-arm"
    )
    lag: int = option(20, "control periods the arm may trail the model's predicted V̂", flag="--handover-lag")
    budget: float = option(
        1.0,
        "M2 acts at most this multiple of the shortest training demonstration's duration (0: no limit)",
        flag="--handover-budget",
    )
    kp: float = option(100.0, "1/s², the goal regulator's stiffness (the recording expert's)", flag="--regulator-kp")
    kd: float = option(20.0, "1/s, the goal regulator's damping (the recording expert's)", flag="--regulator-kd")

    def __post_init__(self) -> None:
        if not (np.isfinite(self.kappa) and self.kappa >= 1):
            raise ConfigError(f"HandoverConfig.kappa must be finite and >= 1, got {self.kappa!r}")
        for name in ("terminal", "arm_terminal"):
            if not 0 <= getattr(self, name) < 1:
                raise ConfigError(f"HandoverConfig.{name} must be in [0, 1), got {getattr(self, name)!r}")
        if isinstance(self.lag, bool) or not isinstance(self.lag, int) or self.lag < 0:
            raise ConfigError(f"HandoverConfig.lag must be an integer >= 0, got {self.lag!r}")
        if not (np.isfinite(self.budget) and self.budget >= 0):
            raise ConfigError(f"HandoverConfig.budget must be finite and >= 0, got {self.budget!r}")
        if not (self.kp > 0 and self.kd > 0 and np.isfinite(self.kp) and np.isfinite(self.kd)):
            raise ConfigError(f"HandoverConfig needs finite kp, kd > 0, got {self.kp!r}, {self.kd!r}")


@dataclass(frozen=True)
class GoalRegulator:
    """Computed-torque PD regulation at ``q_goal`` (2,) rad on ``arm``: τ = M(q) a + c(q, q̇) with
    a = kp (q_goal − q) − kd q̇ (rad/s²)."""

    arm: RigidArm
    q_goal: np.ndarray
    kp: float
    kd: float

    def acceleration(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The commanded joint acceleration a (B, 2) rad/s²."""
        return self.kp * (self.q_goal - q) - self.kd * qd

    def act(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Torque (B, 2) N·m (unclipped) for q (B, 2) rad, qd (B, 2) rad/s."""
        q, qd = np.atleast_2d(q), np.atleast_2d(qd)
        return self.arm.torque(q, qd, self.acceleration(q, qd), np)


class Handover:
    """``policy`` (an M2 :class:`~arm_imitation.learn.deploy.Policy`) under the supervisor, for one
    lock-step batch of ``n_rows`` rollouts that all start at the first call; ``demo_steps``: the shortest
    training demonstration in control periods (M2's time is ``config.budget`` times it; None: no limit).
    ``handover_step`` (n_rows,) is the control step of each row's handover (−1: M2 throughout) and
    ``handover_reason`` (n_rows,) its first failed test, one of :data:`HANDOVER_REASONS` (None: M2 throughout)."""

    def __init__(
        self, policy, regulator: GoalRegulator, config: HandoverConfig, n_rows: int, demo_steps: int | None = None
    ) -> None:
        if getattr(policy, "P", None) is None or not (policy.certificate or {}).get("A_CL"):
            raise ConfigError("the handover supervisor needs an M2 policy with its certificate (A_CL and P)")
        self.policy, self.regulator, self.config = policy, regulator, config
        self.A_CL = np.asarray(policy.certificate["A_CL"], dtype=np.float64)
        self.handover_step = np.full(int(n_rows), -1)
        self.handover_reason: list[str | None] = [None] * int(n_rows)
        use_budget = demo_steps is not None and config.budget > 0
        self.budget_steps = int(np.ceil(config.budget * demo_steps)) if use_budget else None
        self._z = self._v0 = None
        self._v_hat: deque[np.ndarray] = deque(maxlen=config.lag + 1)  # V̂_{max(k−d, 0)} .. V̂_k
        self._k = 0

    def _predicted(self, rows: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """V̂_k and V̂_{max(k−d, 0)} of ``rows`` (advancing the model's closed loop one step per call)."""
        if self._z is None:
            self._z = np.zeros((len(self.handover_step), z.shape[1]))
            self._z[rows] = z
        else:
            self._z = self._z @ self.A_CL.T
        v_hat = np.einsum("bi,ij,bj->b", self._z, self.policy.P, self._z)
        if self._v0 is None:
            self._v0 = v_hat.copy()
        self._v_hat.append(v_hat)
        return v_hat[rows], self._v_hat[0][rows]

    def act_rows(self, rows, q, qd) -> np.ndarray:
        """Torque (n, 2) N·m of the live ``rows`` (n,) (indices into the batch) at q, qd (n, 2)."""
        rows = np.asarray(rows, dtype=int)
        q, qd = np.atleast_2d(q), np.atleast_2d(qd)
        if len(rows) != len(q) or (len(rows) and rows.max() >= len(self.handover_step)):
            raise DataShapeError(f"handover: {len(q)} states for rows {rows.tolist()} of {len(self.handover_step)}")
        tau, z = self.policy.act_lifted(q, qd)
        v = np.einsum("bi,ij,bj->b", z, self.policy.P, z)
        v_hat, v_lag = self._predicted(rows, z)
        cfg = self.config
        v0 = self._v0[rows]
        out_of_time = self.budget_steps is not None and self._k >= self.budget_steps
        failed = np.stack(
            [
                ~(v <= cfg.kappa * v_lag),
                v_hat <= cfg.terminal * v0,
                v < cfg.arm_terminal * v0,
                np.full(len(rows), out_of_time),
            ]
        )
        fresh = failed.any(0) & (self.handover_step[rows] < 0)
        for i, reason in zip(rows[fresh], failed[:, fresh].argmax(0)):
            self.handover_step[i], self.handover_reason[i] = self._k, HANDOVER_REASONS[reason]
        self._k += 1
        handed = self.handover_step[rows] >= 0
        if handed.any():
            tau[handed] = self.regulator.act(q[handed], qd[handed])
        return tau

    def act(self, q, qd) -> np.ndarray:
        """Torque (B, 2) N·m when every row of the batch is live."""
        return self.act_rows(np.arange(len(np.atleast_2d(q))), q, qd)

    def lyapunov(self, q, qd) -> np.ndarray:
        """M2's zᵀ P z (B,), recorded beside the rollout as for the plain policy."""
        return self.policy.lyapunov(q, qd)
