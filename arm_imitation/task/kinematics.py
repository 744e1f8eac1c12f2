"""Planar two-link arm kinematics in pure numpy (no MuJoCo).

Conventions (match ``models/two_link_arm``): the shoulder sits at the origin of the arm plane, joint
angles are measured counter-clockwise, ``q = (shoulder, elbow)`` in radians, and the elbow angle is
relative to the upper arm. The end-effector position is

    x = l1 cos q1 + l2 cos(q1 + q2),   y = l1 sin q1 + l2 sin(q1 + q2)      (metres).

All functions broadcast over leading axes: ``q`` of shape (..., 2) gives positions (..., 2) and
Jacobians (..., 2, 2). The inverse kinematics always returns the same elbow branch (``elbow_sign``
+1: q2 in [0, pi]; -1: q2 in [-pi, 0]), so a continuous task-space path gives continuous angles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arm_imitation.errors import ConfigError, UnreachableMappingError


@dataclass(frozen=True)
class TwoLinkKinematics:
    """Link lengths ``l1``, ``l2`` in metres and the elbow branch used by :meth:`ik`."""

    l1: float = 0.30
    l2: float = 0.25
    elbow_sign: int = 1

    def __post_init__(self) -> None:
        if not (np.isfinite(self.l1) and np.isfinite(self.l2) and self.l1 > 0 and self.l2 > 0):
            raise ConfigError(f"link lengths must be finite and > 0 m, got l1={self.l1}, l2={self.l2}")
        if self.elbow_sign not in (1, -1):
            raise ConfigError(f"elbow_sign must be +1 or -1, got {self.elbow_sign!r}")

    @property
    def reach(self) -> tuple[float, float]:
        """Inner and outer radius (m) of the reachable annulus: (|l1 - l2|, l1 + l2)."""
        return abs(self.l1 - self.l2), self.l1 + self.l2

    def fk(self, q: np.ndarray) -> np.ndarray:
        """End-effector position (..., 2) in metres for joint angles ``q`` (..., 2) in radians."""
        q = np.asarray(q, dtype=float)
        q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
        x = self.l1 * np.cos(q1) + self.l2 * np.cos(q12)
        y = self.l1 * np.sin(q1) + self.l2 * np.sin(q12)
        return np.stack([x, y], axis=-1)

    def elbow_cosine(self, p: np.ndarray) -> np.ndarray:
        """cos(q2) (...,) needed to reach positions ``p`` (..., 2) in metres; |value| > 1 is unreachable."""
        p = np.asarray(p, dtype=float)
        r2 = np.sum(p * p, axis=-1)
        return (r2 - self.l1**2 - self.l2**2) / (2.0 * self.l1 * self.l2)

    def ik(self, p: np.ndarray) -> np.ndarray:
        """Joint angles (..., 2) in radians reaching ``p`` (..., 2) in metres, on branch ``elbow_sign``.

        Raises UnreachableMappingError (naming the first offending index) if any point lies outside
        the annulus |l1 - l2| <= |p| <= l1 + l2 (with a 1e-12 relative tolerance).
        """
        p = np.asarray(p, dtype=float)
        c2 = self.elbow_cosine(p)
        bad = np.flatnonzero(~(np.abs(c2) <= 1.0 + 1e-12))
        if bad.size:
            i = int(bad[0])
            inner, outer = self.reach
            raise UnreachableMappingError(
                f"point {i} at {p.reshape(-1, 2)[i].tolist()} m is outside the reachable annulus "
                f"[{inner:.3f}, {outer:.3f}] m"
            )
        q2 = self.elbow_sign * np.arccos(np.clip(c2, -1.0, 1.0))
        q1 = np.arctan2(p[..., 1], p[..., 0]) - np.arctan2(self.l2 * np.sin(q2), self.l1 + self.l2 * np.cos(q2))
        q1 = (q1 + np.pi) % (2.0 * np.pi) - np.pi
        return np.stack([q1, q2], axis=-1)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """d(fk)/dq, shape (..., 2, 2), rows = (x, y), columns = (q1, q2), in metres per radian."""
        q = np.asarray(q, dtype=float)
        q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
        s1, c1 = np.sin(q1), np.cos(q1)
        s12, c12 = np.sin(q12), np.cos(q12)
        row_x = np.stack([-self.l1 * s1 - self.l2 * s12, -self.l2 * s12], axis=-1)
        row_y = np.stack([self.l1 * c1 + self.l2 * c12, self.l2 * c12], axis=-1)
        return np.stack([row_x, row_y], axis=-2)

    def jacobian_dot(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Time derivative of the Jacobian (..., 2, 2) for angles ``q`` and rates ``qd`` (rad/s)."""
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
        w1, w12 = qd[..., 0], qd[..., 0] + qd[..., 1]
        a = self.l1 * w1
        b = self.l2 * w12
        row_x = np.stack([-a * np.cos(q1) - b * np.cos(q12), -b * np.cos(q12)], axis=-1)
        row_y = np.stack([-a * np.sin(q1) - b * np.sin(q12), -b * np.sin(q12)], axis=-1)
        return np.stack([row_x, row_y], axis=-2)

    def joint_velocities(self, q: np.ndarray, yd: np.ndarray) -> np.ndarray:
        """Joint rates (..., 2) in rad/s from task velocity ``yd`` (..., 2) in m/s: qd = J(q)^-1 yd."""
        return np.linalg.solve(self.jacobian(q), np.asarray(yd, dtype=float)[..., None])[..., 0]

    def joint_accelerations(self, q: np.ndarray, qd: np.ndarray, ydd: np.ndarray) -> np.ndarray:
        """Joint accelerations (..., 2) in rad/s^2: qdd = J^-1 (ydd - Jdot qd), ``ydd`` in m/s^2."""
        qd = np.asarray(qd, dtype=float)
        rhs = np.asarray(ydd, dtype=float) - np.einsum("...ij,...j->...i", self.jacobian_dot(q, qd), qd)
        return np.linalg.solve(self.jacobian(q), rhs[..., None])[..., 0]

    def task_velocity(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """End-effector velocity (..., 2) in m/s: J(q) qd."""
        return np.einsum("...ij,...j->...i", self.jacobian(q), np.asarray(qd, dtype=float))
