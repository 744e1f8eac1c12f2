"""The learner's state from joint measurements: joint ``[q − q_goal, q̇]`` or task ``[y − y_goal, ẏ]``.

The task map is planar 2-link forward kinematics identified exactly from samples of the plant's own
kinematics (``sim.plant.Plant.task_map``; any base offset, rotation or reflection), so training and
deployment use one map. Pure numpy.
"""

from __future__ import annotations

import numpy as np

from arm_imitation.errors import ConfigError, McapReadError

STATE_SPACES = ("joint", "task")

TASK_FEATURES = ("1", "cos q1", "sin q1", "cos(q1+q2)", "sin(q1+q2)")


def _features(q: np.ndarray) -> np.ndarray:
    a, b = q[..., 0], q[..., 0] + q[..., 1]
    return np.stack([np.ones_like(a), np.cos(a), np.sin(a), np.cos(b), np.sin(b)], axis=-1)


def _feature_rates(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    a, b = q[..., 0], q[..., 0] + q[..., 1]
    wa, wb = qd[..., 0], qd[..., 0] + qd[..., 1]
    return np.stack([np.zeros_like(a), -np.sin(a) * wa, np.cos(a) * wa, -np.sin(b) * wb, np.cos(b) * wb], axis=-1)


def fit_task_map(q: np.ndarray, ee: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Planar 2-link forward kinematics identified from samples: ee ≈ F(q) @ C.

    F(q) = [1, cos q1, sin q1, cos(q1+q2), sin(q1+q2)] (T, 5); C (5, 2) holds the base offset and the
    link lengths in whatever frame and angle convention the plant uses (any rotation/reflection).
    q (T, 2) rad, ee (T, 2) m. Raises McapReadError if the fit misses a sample by more than tol m.
    """
    F = _features(np.asarray(q, dtype=np.float64))
    C, *_ = np.linalg.lstsq(F, np.asarray(ee, dtype=np.float64), rcond=None)
    worst = float(np.max(np.abs(F @ C - ee)))
    if worst > tol:
        raise McapReadError(
            f"end-effector positions are not planar 2-link kinematics of q "
            f"(worst residual {worst:.3g} m > {tol} m); cannot build the task-space state"
        )
    return C


def state_from_joints(q: np.ndarray, qd: np.ndarray, space: str, q_goal, task_map) -> np.ndarray:
    """Learner state (..., 4) in physical units from q (..., 2) rad and qd (..., 2) rad/s.

    joint: [q − q_goal, q̇]; task: [y − y_goal, ẏ] with y = F(q) C and ẏ = (dF/dt) C, C = task_map (5, 2).
    """
    q = np.asarray(q, dtype=np.float64)
    qd = np.asarray(qd, dtype=np.float64)
    q_goal = np.asarray(q_goal, dtype=np.float64)
    if space == "joint":
        return np.concatenate([q - q_goal, qd], axis=-1)
    if space == "task":
        C = np.asarray(task_map, dtype=np.float64)
        y = (_features(q) - _features(q_goal)) @ C
        return np.concatenate([y, _feature_rates(q, qd) @ C], axis=-1)
    raise ConfigError(f"unknown state space {space!r}; valid: {list(STATE_SPACES)}")
