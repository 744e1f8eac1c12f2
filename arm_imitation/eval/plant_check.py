"""Plant-level stability check: linearise the REAL closed loop (MuJoCo + policy) at the goal.

ρ(A_CL) < 1 certifies the learned *model*, not the arm. Here the one-control-period map of the
real closed loop, F(x) = state after one zero-order-hold period of τ = clip(policy(x)) from
x = [q, q̇] (rad, rad/s), is differentiated by central finite differences at the goal
x* = [q_goal, 0]: J[:, j] = (F(x* + h e_j) − F(x* − h e_j)) / 2h, all 9 states in one lock-step batch.
The check passes when ρ(J) < 1. It also reports how far the goal is from being an equilibrium
(one-period drift) and the closed loop's actual fixed point (chord-Newton iteration with J) as an
end-effector offset from the goal in mm, and the policy's own feedback gains at the goal,
−∂τ/∂q (N·m/rad) and −∂τ/∂q̇ (N·m·s/rad), by central differences of its torque: how stiffly it holds
the arm there, to set beside a demonstrator's (the computed-torque expert's is M(q_goal)·kp − ∂g/∂q).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arm_imitation.errors import ConfigError
from arm_imitation.sim.engine import EngineConfig, RolloutBatch, simulate
from arm_imitation.sim.plant import Plant, TorquePolicy


@dataclass(frozen=True)
class PlantCheckConfig:
    """h: finite-difference step (rad for q, rad/s for q̇); newton_iters / newton_tol (state norm);
    max_offset: the fixed-point search gives up beyond this state distance from the goal."""

    h: float = 1e-6
    newton_iters: int = 30
    newton_tol: float = 1e-12
    max_offset: float = 0.2

    def __post_init__(self) -> None:
        if not (0 < self.h < 1e-2) or self.newton_iters < 0 or self.newton_tol <= 0 or self.max_offset <= 0:
            raise ConfigError(f"need 0 < h < 1e-2, newton_iters >= 0, newton_tol > 0; got {self}")


def one_period(plant: Plant, policy: TorquePolicy, x: np.ndarray, threads: int = 1) -> np.ndarray:
    """F(x) (n, 4): [q, q̇] after one control period of the closed loop from each row of x (n, 4).

    Rows whose simulation failed come back NaN.
    """
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    names = tuple(f"fd/{i}" for i in range(len(x)))
    batch = RolloutBatch(names, ("plant_check",) * len(x), x[:, :2], x[:, 2:], n_steps=2)
    res = simulate(plant, policy, batch, EngineConfig(threads=threads, lyapunov=False))
    return np.concatenate([res.q[:, 1], res.qd[:, 1]], axis=1)


def _central_jacobian(f, x0: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(∂f/∂x (m, n), f(x0) (m,)) by central differences with step ``h`` around x0 (n,), for a map
    ``f`` of a batch of states (B, n) -> (B, m), evaluated once on x0 and its 2n neighbours."""
    x0 = np.asarray(x0, dtype=np.float64)
    n = x0.size
    E = h * np.eye(n)
    F = np.asarray(f(np.vstack([x0, x0 + E, x0 - E])), dtype=np.float64)
    return (F[1 : n + 1] - F[n + 1 :]).T / (2 * h), F[0]


def linearise(plant: Plant, policy: TorquePolicy, x0: np.ndarray, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """(J (4, 4), F(x0) (4,)) by central differences around x0 (4,)."""
    return _central_jacobian(lambda x: one_period(plant, policy, x), x0, h)


def goal_gains(policy: TorquePolicy, q_goal: np.ndarray, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """(−∂τ/∂q (2, 2) N·m/rad, −∂τ/∂q̇ (2, 2) N·m·s/rad) of the policy's torque at (q_goal, 0), by
    central differences with step ``h`` (rad, rad/s)."""
    x_goal = np.concatenate([np.asarray(q_goal, dtype=np.float64), np.zeros(2)])
    D, _ = _central_jacobian(lambda x: policy.act(x[:, :2], x[:, 2:]), x_goal, h)  # (2, 4): ∂τ/∂[q, q̇]
    return -D[:, :2], -D[:, 2:]


def _fixed_point(plant, policy, x, J, cfg: PlantCheckConfig) -> tuple[np.ndarray | None, float]:
    """Chord-Newton on F(x) − x = 0 with the goal's J, kept within ``cfg.max_offset`` of the start;
    (fixed point or None, final residual)."""
    try:
        step_mat = np.linalg.inv(J - np.eye(4))
    except np.linalg.LinAlgError:
        return None, float("nan")
    x0, res = x.copy(), float("nan")
    for _ in range(cfg.newton_iters):
        r = one_period(plant, policy, x)[0] - x
        res = float(np.linalg.norm(r))
        if not np.isfinite(res) or res < cfg.newton_tol:
            break
        x = x - step_mat @ r
        if np.linalg.norm(x - x0) > cfg.max_offset:
            return None, res
    return (x if np.isfinite(res) and res < 1e3 * cfg.newton_tol else None), res


def plant_check(plant: Plant, policy: TorquePolicy, config: PlantCheckConfig = PlantCheckConfig()) -> dict:
    """JSON-ready result: rho_plant, eigenvalues, J, rho_model (ρ(A_CL) from the certificate, or None),
    passed (ρ_plant < 1), goal drift over one period, the actual equilibrium's offset (mm) and the
    policy's gains at the goal (:func:`goal_gains`)."""
    x_goal = np.concatenate([plant.q_goal, np.zeros(2)])
    J, F0 = linearise(plant, policy, x_goal, config.h)
    if not np.all(np.isfinite(J)):
        return {
            "rho_plant": None,
            "passed": False,
            "reason": "simulation failed near the goal",
            "rho_model": _model_rho(policy),
        }
    eig = np.linalg.eigvals(J)
    rho = float(np.max(np.abs(eig)))
    x_eq, residual = _fixed_point(plant, policy, x_goal.copy(), J, config)
    drift_mm = 1e3 * float(np.linalg.norm(plant.kin.fk(F0[:2]) - plant.goal_xy))
    offset = None if x_eq is None else 1e3 * float(np.linalg.norm(plant.kin.fk(x_eq[:2]) - plant.goal_xy))
    order = np.argsort(-np.abs(eig))
    stiffness, damping = goal_gains(policy, plant.q_goal, config.h)
    return {
        "rho_plant": rho,
        "eigenvalues": [[float(e.real), float(e.imag)] for e in eig[order]],
        "jacobian": J.tolist(),
        "rho_model": _model_rho(policy),
        "passed": bool(rho < 1.0),
        "goal_drift_mm": drift_mm,
        "goal_drift_state": float(np.linalg.norm(F0 - x_goal)),
        "equilibrium_offset_mm": offset,
        "equilibrium": None if x_eq is None else x_eq.tolist(),
        "equilibrium_residual": residual if np.isfinite(residual) else None,
        "goal_stiffness": stiffness.tolist(),
        "goal_damping": damping.tolist(),
        "fd_step": config.h,
        "control_period": plant.control_period,
    }


def _model_rho(policy) -> float | None:
    cert = getattr(policy, "certificate", None) or {}
    rho = cert.get("spectral_radius")
    return None if rho is None else float(rho)
