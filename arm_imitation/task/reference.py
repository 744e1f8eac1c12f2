"""Smooth end-effector references from LASA paths, and the joint trajectories that realise them.

Why a re-timed spline. A LASA demo starts and ends moving: its recorded speed drops from ~10-20
mm/s to exactly 0 in one 2.5 ms sample, and many demos start at >10 mm/s. An interpolating spline
clamped to zero end velocity through those samples would have to stop inside that last sample,
i.e. command an acceleration of several m/s^2 for a few ms (an impulse the torque limits forbid).
Instead we keep the path's *geometry* and change its *timing*:

    y(t) = P(sigma(t)),  P = CubicSpline(t_LASA, p) (not-a-knot, passes through every sample)

where the time warp sigma has sigma' = 1 in the middle and ramps sigma' 0 -> 1 over ``ramp_time``
at the start and 1 -> 0 at the end with the quintic smootherstep S(x) = 10x^3 - 15x^4 + 6x^5. Since
S(0) = S'(0) = S''(0) = 0 (and likewise at 1), the reference starts and ends at rest with zero
acceleration and continuous jerk; each ramp covers ramp_time / 2 of path time, so the reference
lasts t_LASA_end + ramp_time. Derivatives are exact (chain rule on the spline), never finite
differences: y' = P'(sigma) sigma', y'' = P''(sigma) sigma'^2 + P'(sigma) sigma''.

Joint trajectories follow from the task-space derivatives through the Jacobian
(qd = J^-1 y', qdd = J^-1 (y'' - Jdot qd)). Pure numpy/scipy; no MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arm_imitation.errors import ConfigError
from arm_imitation.task.kinematics import TwoLinkKinematics


def smootherstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S(x) = 10x^3 - 15x^4 + 6x^5 on [0, 1] (clipped outside): returns (integral_0^x S, S, S')."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    integral = 2.5 * x**4 - 3.0 * x**5 + x**6
    return integral, 10 * x**3 - 15 * x**4 + 6 * x**5, 30 * x**2 - 60 * x**3 + 30 * x**4


@dataclass(frozen=True)
class ReferenceConfig:
    """``ramp_time`` (s): smooth start/stop ramp length; ``settle_time`` (s): hold at the goal."""

    ramp_time: float = 0.5
    settle_time: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.ramp_time) and self.ramp_time > 0):
            raise ConfigError(f"ramp_time must be > 0 s, got {self.ramp_time!r}")
        if not (np.isfinite(self.settle_time) and self.settle_time >= 0):
            raise ConfigError(f"settle_time must be >= 0 s, got {self.settle_time!r}")


class RetimedPath:
    """A path ``pos`` (T, 2) sampled at times ``t`` (T,) in s, re-timed to start and stop at rest.

    Units follow ``pos`` (metres in this project). ``duration`` = t[-1] - t[0] + ramp_time.
    """

    def __init__(self, t: np.ndarray, pos: np.ndarray, ramp_time: float = 0.5) -> None:
        t = np.asarray(t, dtype=float).ravel()
        pos = np.asarray(pos, dtype=float)
        if pos.shape != (t.size, 2) or t.size < 4:
            raise ConfigError(f"need t (T,) and pos (T, 2) with T >= 4, got {t.shape}, {pos.shape}")
        if not np.all(np.diff(t) > 0):
            raise ConfigError("path times must be strictly increasing")
        self.path_time = float(t[-1] - t[0])
        if not 0 < ramp_time <= self.path_time:
            raise ConfigError(f"ramp_time must be in (0, {self.path_time:.3f}] s, got {ramp_time}")
        from scipy.interpolate import CubicSpline  # imported on use: the config is read without scipy

        self._spline = CubicSpline(t - t[0], pos, bc_type="not-a-knot")
        self.ramp_time = float(ramp_time)
        self.duration = self.path_time + self.ramp_time
        self.start = pos[0].copy()
        self.end = self._spline(self.path_time)

    def warp(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Path time sigma(t) and its first two derivatives, each (N,), for times ``t`` (N,) in s."""
        t = np.asarray(t, dtype=float)
        d = self.ramp_time
        up_i, up_s, up_ds = smootherstep(t / d)
        dn_i, dn_s, dn_ds = smootherstep((self.duration - t) / d)
        middle = (t > d) & (t < self.duration - d)
        start = t <= d
        sigma = np.where(start, d * up_i, np.where(middle, d / 2 + (t - d), self.path_time - d * dn_i))
        rate = np.where(start, up_s, np.where(middle, 1.0, dn_s))
        curv = np.where(start, up_ds / d, np.where(middle, 0.0, -dn_ds / d))
        return sigma, rate, curv

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration (N, 2) each at times ``t`` (N,) in s (constant outside)."""
        sigma, rate, curv = self.warp(np.asarray(t, dtype=float).ravel())
        p0, p1, p2 = self._spline(sigma), self._spline(sigma, 1), self._spline(sigma, 2)
        y = p0
        yd = p1 * rate[:, None]
        ydd = p2 * (rate**2)[:, None] + p1 * curv[:, None]
        return y, yd, ydd


@dataclass(frozen=True)
class JointReference:
    """A reference sampled at control times: ``t`` (N,) s; task ``y, yd, ydd`` (N, 2) in m, m/s,
    m/s^2; joints ``q, qd, qdd`` (N, 2) in rad, rad/s, rad/s^2."""

    t: np.ndarray
    y: np.ndarray
    yd: np.ndarray
    ydd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)


def joint_reference(
    t: np.ndarray, y: np.ndarray, yd: np.ndarray, ydd: np.ndarray, kin: TwoLinkKinematics
) -> JointReference:
    """Joint trajectory for task samples (N, 2) via IK and the Jacobian (no finite differences)."""
    q = kin.ik(y)
    qd = kin.joint_velocities(q, yd)
    qdd = kin.joint_accelerations(q, qd, ydd)
    return JointReference(np.asarray(t, dtype=float), y, yd, ydd, q, qd, qdd)


def control_times(duration: float, control_period: float) -> np.ndarray:
    """Sample times k * control_period, k = 0..N-1, with the last sample at or after ``duration``."""
    if not (np.isfinite(control_period) and control_period > 0):
        raise ConfigError(f"control_period must be > 0 s, got {control_period!r}")
    n = int(np.ceil(duration / control_period - 1e-9)) + 1
    return np.arange(n) * control_period


def sample_path(path: RetimedPath, kin: TwoLinkKinematics, control_period: float, settle_time: float) -> JointReference:
    """Sample ``path`` at the control period through its end plus ``settle_time`` s at the goal.

    One extra sample beyond the last control step is included so a zero-order-hold controller can
    use the interval [t_k, t_k+1] for every recorded step k (the recorder drops it).
    """
    t = control_times(path.duration + settle_time, control_period)
    t = np.append(t, t[-1] + control_period)
    y, yd, ydd = path.evaluate(t)
    return joint_reference(t, y, yd, ydd, kin)


def hold_reference(goal: np.ndarray, kin: TwoLinkKinematics, control_period: float, duration: float) -> JointReference:
    """Constant reference at ``goal`` (2,) m for ``duration`` s (plus the extra ZOH sample)."""
    t = control_times(duration, control_period)
    t = np.append(t, t[-1] + control_period)
    y = np.broadcast_to(np.asarray(goal, dtype=float), (t.size, 2)).copy()
    zeros = np.zeros_like(y)
    return joint_reference(t, y, zeros, zeros.copy(), kin)
