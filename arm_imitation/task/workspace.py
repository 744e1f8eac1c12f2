"""Affine map from LASA coordinates (mm) into the arm's workspace (m), with reachability checks.

The map is a uniform scale plus a translation that puts the LASA attractor (every LASA demo ends at
the origin) on the chosen goal:

    p_workspace [m] = goal [m] + scale [m/mm] * p_LASA [mm]

Velocities and accelerations map with the scale only. The default, goal = (0.30, 0.15) m and
scale = 0.003 m/mm, keeps all 30 x 7 demos inside the annulus of a 0.30 / 0.25 m arm with the elbow
in 0.67-2.61 rad (measured; RShape reaches furthest out, NShape comes closest in), clear of both
elbow singularities (q2 = 0 stretched, q2 = pi folded) by more than the default 0.3 rad margin.

Pure numpy; no MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arm_imitation.errors import ConfigError, UnreachableMappingError
from arm_imitation.task.kinematics import TwoLinkKinematics


@dataclass(frozen=True)
class WorkspaceMap:
    """``goal`` (2,) in metres (image of the LASA origin) and ``scale`` in metres per LASA mm."""

    goal: tuple[float, float] = (0.30, 0.15)
    scale: float = 0.003

    def __post_init__(self) -> None:
        goal = tuple(float(v) for v in self.goal)
        if len(goal) != 2 or not all(np.isfinite(goal)):
            raise ConfigError(f"goal must be two finite numbers in metres, got {self.goal!r}")
        object.__setattr__(self, "goal", goal)
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ConfigError(f"scale must be finite and > 0 m/mm, got {self.scale!r}")

    def to_workspace(self, pos_mm: np.ndarray) -> np.ndarray:
        """Positions (..., 2) in LASA mm -> workspace positions (..., 2) in metres."""
        return np.asarray(self.goal) + self.scale * np.asarray(pos_mm, dtype=float)

    def to_workspace_rate(self, rate_mm: np.ndarray) -> np.ndarray:
        """Velocities or accelerations (..., 2) in mm/s[^2] -> m/s[^2] (scale only)."""
        return self.scale * np.asarray(rate_mm, dtype=float)

    def to_lasa(self, pos_m: np.ndarray) -> np.ndarray:
        """Inverse map: workspace positions (..., 2) in metres -> LASA mm."""
        return (np.asarray(pos_m, dtype=float) - np.asarray(self.goal)) / self.scale

    def as_dict(self) -> dict:
        """JSON-serialisable description (for file metadata)."""
        return {
            "goal_m": list(self.goal),
            "scale_m_per_mm": float(self.scale),
            "formula": "p_m = goal_m + scale_m_per_mm * p_lasa_mm",
        }


@dataclass(frozen=True)
class ReachabilityLimits:
    """How close a mapped path may come to the elbow singularities and joint limits.

    ``singularity_margin`` (rad): the elbow angle must satisfy margin <= |q2| <= pi - margin, i.e.
    the end-effector radius stays inside a shrunken annulus (see :func:`safe_annulus`).
    ``joint_ranges`` ((lo, hi), (lo, hi)) in rad, or None to skip the joint-range check.
    """

    singularity_margin: float = 0.3
    joint_ranges: tuple[tuple[float, float], tuple[float, float]] | None = None

    def __post_init__(self) -> None:
        if not (0.0 <= self.singularity_margin < np.pi / 2):
            raise ConfigError(f"singularity_margin must be in [0, pi/2) rad, got {self.singularity_margin!r}")
        if self.joint_ranges is not None:
            for lo, hi in self.joint_ranges:
                if not lo < hi:
                    raise ConfigError(f"joint range must have lo < hi, got {self.joint_ranges!r}")


def safe_annulus(kin: TwoLinkKinematics, margin: float) -> tuple[float, float]:
    """Radii (m) between which the elbow stays ``margin`` rad away from both singularities."""
    r_in = np.sqrt(kin.l1**2 + kin.l2**2 + 2 * kin.l1 * kin.l2 * np.cos(np.pi - margin))
    r_out = np.sqrt(kin.l1**2 + kin.l2**2 + 2 * kin.l1 * kin.l2 * np.cos(margin))
    return float(r_in), float(r_out)


def _describe(i: int, pos_m: np.ndarray, wmap: WorkspaceMap | None, label: str) -> str:
    where = f"sample {i} of {label} at ({pos_m[i, 0]:.4f}, {pos_m[i, 1]:.4f}) m"
    if wmap is not None:
        lasa = wmap.to_lasa(pos_m[i])
        where += f" (LASA ({lasa[0]:.2f}, {lasa[1]:.2f}) mm)"
    return where


def _problems(pos_m: np.ndarray, kin: TwoLinkKinematics, limits: ReachabilityLimits):
    """Joint angles (T, 2) (NaN where unreachable) and [(mask (T,), message(i) -> str)] per check."""
    inner, outer = kin.reach
    r = np.linalg.norm(pos_m, axis=-1)
    outside = ~((r >= inner) & (r <= outer))
    q = np.full_like(pos_m, np.nan)
    q[~outside] = kin.ik(pos_m[~outside])
    m = limits.singularity_margin
    lo, hi = safe_annulus(kin, m)
    checks = [
        (
            outside,
            lambda i: (
                f"radius {r[i]:.4f} m is outside the reachable annulus [{inner:.4f}, "
                f"{outer:.4f}] m; reduce the scale or move the goal"
            ),
        ),
        (
            ~outside & ((np.abs(q[:, 1]) < m) | (np.abs(q[:, 1]) > np.pi - m)),
            lambda i: (
                f"elbow angle {q[i, 1]:.3f} rad is within the singularity margin {m} rad "
                f"(allowed radius [{lo:.4f}, {hi:.4f}] m)"
            ),
        ),
    ]
    for j, (jlo, jhi) in enumerate(limits.joint_ranges or ()):
        checks.append(
            (
                ~outside & ((q[:, j] < jlo) | (q[:, j] > jhi)),
                lambda i, j=j, jlo=jlo, jhi=jhi: (
                    f"joint {j} angle {q[i, j]:.3f} rad is outside its range [{jlo}, {jhi}] rad"
                ),
            )
        )
    return q, checks


def check_reachable(
    pos_m: np.ndarray,
    kin: TwoLinkKinematics,
    limits: ReachabilityLimits = ReachabilityLimits(),
    wmap: WorkspaceMap | None = None,
    label: str = "path",
) -> np.ndarray:
    """Check workspace points (T, 2) in metres and return their joint angles (T, 2) in radians.

    Raises UnreachableMappingError naming the first sample that leaves the reachable annulus, comes
    within ``limits.singularity_margin`` of an elbow singularity, or leaves ``limits.joint_ranges``.
    """
    pos_m = np.asarray(pos_m, dtype=float).reshape(-1, 2)
    q, checks = _problems(pos_m, kin, limits)
    bad = np.any([mask for mask, _ in checks], axis=0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        message = next(describe for mask, describe in checks if mask[i])(i)
        raise UnreachableMappingError(f"{_describe(i, pos_m, wmap, label)}: {message}")
    return q
