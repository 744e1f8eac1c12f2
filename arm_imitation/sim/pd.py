"""A joint-space PD controller with the policy interface: the reference policy of the engine's tests."""

from __future__ import annotations

import numpy as np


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
