"""Rigid-body dynamics of the planar two-link arm in closed form (no MuJoCo), for numpy or torch.

With joint angles q = (q1, q2) (rad, elbow relative to the upper arm, as in
:mod:`arm_imitation.task.kinematics`), link masses m_i (kg), centre-of-mass distances c_i (m) from
each link's joint along the link, inertias I_i (kg m²) of each link about the axis through its
centre of mass normal to the arm plane, upper-arm length l1 (m), viscous joint damping d (N·m·s/rad)
and the in-plane gravity g = (g_x, g_y) (m/s²), the joint torque that produces the acceleration
q̈ = a is

    τ = M(q) a + c(q, q̇),   c = C(q, q̇) + G(q) + d ⊙ q̇

    M11 = I1 + I2 + m1 c1² + m2 (l1² + c2² + 2 l1 c2 cos q2),  M12 = I2 + m2 (c2² + l1 c2 cos q2),
    M22 = I2 + m2 c2²,
    C   = h (−2 q̇1 q̇2 − q̇2², q̇1²),  h = m2 l1 c2 sin q2,
    G   = −Σ_i m_i (∂p_i/∂q)ᵀ g   (p_i: link i's centre of mass in the arm plane).

``c`` is MuJoCo's ``qfrc_bias − qfrc_passive`` and ``M`` its joint-space inertia (``mj_fullM``) for
the arm of ``models/two_link_arm`` (tests/test_dynamics.py compares them). Every function takes the
array module ``xp`` (numpy or torch) and broadcasts over leading axes: q, q̇, a, τ are (..., 2).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from arm_imitation.errors import ConfigError


@dataclass(frozen=True)
class RigidArm:
    """Inertial parameters (SI units) of the two links; ``gravity``: the in-plane (g_x, g_y) m/s²."""

    l1: float
    masses: tuple[float, float]
    com: tuple[float, float]
    inertia: tuple[float, float]
    damping: tuple[float, float]
    gravity: tuple[float, float]

    def __post_init__(self) -> None:
        for name in ("masses", "com", "inertia", "damping", "gravity"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 2 or not all(np.isfinite(value)):
                raise ConfigError(f"RigidArm.{name} must be two finite numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        positive = (self.l1, *self.masses, *self.inertia)
        if not all(np.isfinite(positive)) or min(positive) <= 0 or min(self.damping) < 0:
            raise ConfigError(f"RigidArm needs l1, masses, inertia > 0 and damping >= 0, got {self}")

    def as_dict(self) -> dict:
        """JSON-ready fields (``RigidArm(**d)`` rebuilds it)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def mass_matrix(self, q, xp):
        """M(q): (..., 2) -> (M11, M12, M22), each (...) (M is symmetric positive definite)."""
        (m1, m2), (c1, c2), (i1, i2), l1 = self.masses, self.com, self.inertia, self.l1
        cos2 = xp.cos(q[..., 1])
        m22 = xp.full_like(cos2, i2 + m2 * c2**2)
        m12 = i2 + m2 * (c2**2 + l1 * c2 * cos2)
        m11 = i1 + i2 + m1 * c1**2 + m2 * (l1**2 + c2**2 + 2.0 * l1 * c2 * cos2)
        return m11, m12, m22

    def bias(self, q, qd, xp):
        """c(q, q̇) = Coriolis/centrifugal + gravity + damping torque (..., 2) N·m (τ at q̈ = 0)."""
        (m1, m2), (c1, c2), l1 = self.masses, self.com, self.l1
        gx, gy = self.gravity
        q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
        w1, w2 = qd[..., 0], qd[..., 1]
        h = m2 * l1 * c2 * xp.sin(q[..., 1])
        # ∂p/∂q1 · g for each centre of mass: d/dq1 of (cos, sin) is (−sin, cos).
        along1 = -xp.sin(q1) * gx + xp.cos(q1) * gy
        along12 = -xp.sin(q12) * gx + xp.cos(q12) * gy
        g2 = -m2 * c2 * along12
        g1 = -(m1 * c1 + m2 * l1) * along1 + g2
        tau1 = h * (-2.0 * w1 * w2 - w2 * w2) + g1 + self.damping[0] * w1
        tau2 = h * w1 * w1 + g2 + self.damping[1] * w2
        return xp.stack([tau1, tau2], -1)

    def torque(self, q, qd, a, xp):
        """Inverse dynamics τ = M(q) a + c(q, q̇): (..., 2) each -> (..., 2) N·m."""
        m11, m12, m22 = self.mass_matrix(q, xp)
        c = self.bias(q, qd, xp)
        return xp.stack([m11 * a[..., 0] + m12 * a[..., 1], m12 * a[..., 0] + m22 * a[..., 1]], -1) + c

    def acceleration(self, q, qd, tau, xp):
        """Forward dynamics q̈ = M(q)⁻¹ (τ − c(q, q̇)): the exact inverse of :meth:`torque` (..., 2)."""
        m11, m12, m22 = self.mass_matrix(q, xp)
        r = tau - self.bias(q, qd, xp)
        det = m11 * m22 - m12 * m12
        return xp.stack([(m22 * r[..., 0] - m12 * r[..., 1]) / det, (m11 * r[..., 1] - m12 * r[..., 0]) / det], -1)

    def step(self, q, qd, tau, period: float, substeps: int, xp):
        """State after ``period`` s under the constant torque ``tau``: ``substeps`` semi-implicit Euler
        steps (q̇ += h q̈, then q += h q̇, h = period / substeps). (q⁺, q̇⁺), each (..., 2)."""
        h = period / substeps
        for _ in range(substeps):
            qd = qd + h * self.acceleration(q, qd, tau, xp)
            q = q + h * qd
        return q, qd
