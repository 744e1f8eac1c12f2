"""Scores of closed-loop rollouts against a demonstration, and their aggregates (pure numpy).

Per rollout (arrays sampled at the control period ``dt``; sample 0 is the shared start state):

* ``nse_state``: the paper's normalised squared error over the learner's training state,
  ``Σ_t |x̃_t − x̂_t|² / Σ_t |x̃_t|²`` over the demo's T samples (x̃ demo, x̂ rollout).
* ``nse_task``: the same over the end-effector state ``[y − y_goal, ẏ]`` (m, m/s).
* ``path_rms_mm``: time-aligned RMS end-effector distance over the demo's T samples.
* ``dtw_mm``: dynamic-time-warping distance per sample, ``sqrt(D² / T_demo)`` in mm, where
  ``D = sqrt(min over warping paths Σ |a_i − b_j|²)`` is dtaidistance's DTW (dependent, Euclidean)
  between the whole rollout path and the demo path. A constant offset c gives c; identical paths 0.
* ``final_dist_mm``: end-effector distance to the goal at the last sample.
* ``converged``: see :class:`Criteria` (within 5 mm of the goal and nearly at rest, held over the
  final window). ``diverged``: the simulation failed, or the rollout ends farther from the goal than
  it started (with a floor, see :class:`Criteria`).
* ``max_torque_ratio``: max_t |commanded τ_j| / limit_j per joint (> 1: the actuator saturated).
* ``lyapunov_*`` (M2 only): ``V_t = zᵀPz``; max over t of ``(V_{t+1} − V_t) / V_0`` and whether it
  stays ≤ ``Criteria.lyapunov_rtol`` (default 1e-3: monotone decrease up to 0.1 % of V_0 per control
  period, slack for the zero-order hold), not judging the periods in which a push acts.

Values that cannot be computed (a failed simulation) are None in the records; aggregates treat a
missing NSE as +inf (a failure ranks worst) and report medians with percentile-bootstrap 95 % CIs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.eval import stats as paired_stats
from arm_imitation.settings import option


@dataclass(frozen=True)
class Criteria:
    """Thresholds for ``converged`` / ``diverged`` / Lyapunov monotonicity.

    converged: over the last ``window_s`` seconds every end-effector distance to the goal is
    ≤ ``tol_mm`` and every end-effector speed is ≤ ``rest_speed_mm_s``.
    diverged: failed simulation, or final distance > max(start distance, ``diverge_floor_mm``).
    """

    tol_mm: float = option(5.0, "mm, converged: distance to the goal over the final window")
    rest_speed_mm_s: float = option(5.0, "mm/s, converged: end-effector speed over the final window")
    window_s: float = option(0.5, "s, the final window judged for convergence")
    diverge_floor_mm: float = option(20.0, "mm, diverged: ends farther from the goal than its start and this")
    lyapunov_rtol: float = option(1e-3, "largest rise of zᵀPz per control period, relative to V_0, still monotone")

    def __post_init__(self) -> None:
        for name in ("tol_mm", "rest_speed_mm_s", "window_s", "diverge_floor_mm", "lyapunov_rtol"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"Criteria.{name} must be finite and >= 0, got {value!r}")


def _pair(a, b, what: str) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise DataShapeError(f"{what}: need two (T, n) arrays with the same n, got {a.shape} and {b.shape}")
    return a, b


def nse(pred, ref) -> float:
    """Σ_t |ref_t − pred_t|² / Σ_t |ref_t|² over the first len(ref) samples; pred (T', n), T' ≥ T."""
    pred, ref = _pair(pred, ref, "nse")
    if pred.shape[0] < ref.shape[0]:
        raise DataShapeError(f"nse: prediction has {pred.shape[0]} samples, reference {ref.shape[0]}")
    den = float(np.sum(ref**2))
    if den <= 0:
        raise DataShapeError("nse: the reference trajectory is identically zero")
    return float(np.sum((ref - pred[: ref.shape[0]]) ** 2) / den)


def task_state(ee, ee_vel, goal_xy) -> np.ndarray:
    """End-effector state (T, 4) = [y − y_goal, ẏ] from ee (T, 2) m, ee_vel (T, 2) m/s, goal (2,) m."""
    ee, ee_vel = _pair(ee, ee_vel, "task_state")
    return np.concatenate([ee - np.asarray(goal_xy, dtype=np.float64), ee_vel], axis=1)


def path_rms_mm(ee, ee_ref) -> float:
    """Time-aligned RMS distance (mm) over the first len(ee_ref) samples; ee (T', 2), ee_ref (T, 2) m."""
    ee, ee_ref = _pair(ee, ee_ref, "path_rms_mm")
    d = np.linalg.norm(ee[: ee_ref.shape[0]] - ee_ref, axis=1)
    return float(1e3 * np.sqrt(np.mean(d**2)))


def dtw_distance(a, b) -> float:
    """DTW D = sqrt(min over warping paths Σ |a_i − b_j|²) of a (T1, d) and b (T2, d) (dtaidistance)."""
    from dtaidistance import dtw_ndim

    a, b = _pair(a, b, "dtw_distance")
    return float(dtw_ndim.distance(np.ascontiguousarray(a), np.ascontiguousarray(b), use_c=True))


def dtw_per_sample_mm(ee, ee_ref) -> float:
    """sqrt(D² / len(ee_ref)) in mm for paths in metres (see module docstring)."""
    return float(1e3 * dtw_distance(ee, ee_ref) / np.sqrt(len(ee_ref)))


def converged(dist_m: np.ndarray, speed_m_s: np.ndarray, dt: float, crit: Criteria) -> bool:
    """True if, over the final ``crit.window_s`` (at least one sample), distance (T,) m and speed (T,) m/s
    stay within ``crit.tol_mm`` and ``crit.rest_speed_mm_s``."""
    n = max(1, int(round(crit.window_s / dt)) + 1)
    d, s = 1e3 * np.asarray(dist_m)[-n:], 1e3 * np.asarray(speed_m_s)[-n:]
    return bool(np.all(np.isfinite(d)) and np.all(d <= crit.tol_mm) and np.all(s <= crit.rest_speed_mm_s))


def lyapunov_scores(v: np.ndarray, crit: Criteria, skip: np.ndarray | None = None) -> dict:
    """Monotonicity of V (T,) = zᵀPz along a rollout: max relative increase and the verdict.

    skip (T − 1,) bool, optional: steps k whose change V_{k+1} − V_k is not judged (e.g. while an
    external push acts: the guarantee is about the unforced closed loop).
    """
    v = np.asarray(v, dtype=np.float64)
    if v.size < 2 or not np.all(np.isfinite(v)):
        return {"lyapunov_max_rel_increase": None, "lyapunov_monotone": None}
    dv = np.diff(v)
    if skip is not None:
        dv = dv[~np.asarray(skip, dtype=bool)[: dv.size]]
    rise = float(np.max(dv) / max(v[0], 1e-300)) if dv.size else float("-inf")
    return {
        "lyapunov_max_rel_increase": rise if np.isfinite(rise) else None,
        "lyapunov_monotone": bool(rise <= crit.lyapunov_rtol),
    }


@dataclass(frozen=True)
class ScoreInput:
    """One rollout and its demonstration, in physical units, sampled every ``dt`` seconds.

    x (T', 4) rollout training state, x_ref (T, 4) demo training state (T' ≥ T); ee, ee_vel (T', 2)
    m, m/s; ee_ref, ee_vel_ref (T, 2); goal_xy (2,) m; tau_cmd (T', 2) N·m commanded by the policy;
    torque_limits (2,) N·m; lyapunov (T',) or None; lyapunov_skip (T' − 1,) bool or None, steps not
    judged for monotonicity; sim_failed: the simulation reported a failure (then the arrays hold
    only the samples before it).
    """

    x: np.ndarray
    x_ref: np.ndarray
    ee: np.ndarray
    ee_vel: np.ndarray
    ee_ref: np.ndarray
    ee_vel_ref: np.ndarray
    goal_xy: np.ndarray
    tau_cmd: np.ndarray
    torque_limits: np.ndarray
    dt: float
    sim_failed: bool = False
    lyapunov: np.ndarray | None = None
    lyapunov_skip: np.ndarray | None = None


def _shape_scores(s: ScoreInput) -> dict:
    full = s.x.shape[0] >= s.x_ref.shape[0] and not s.sim_failed
    ref_task = task_state(s.ee_ref, s.ee_vel_ref, s.goal_xy)
    return {
        "nse_state": nse(s.x, s.x_ref) if full else None,
        "nse_task": nse(task_state(s.ee, s.ee_vel, s.goal_xy), ref_task) if full else None,
        "path_rms_mm": path_rms_mm(s.ee, s.ee_ref) if full else None,
        "dtw_mm": dtw_per_sample_mm(s.ee, s.ee_ref) if full else None,
    }


def score(s: ScoreInput, crit: Criteria = Criteria()) -> dict:
    """All per-rollout scores of the module docstring as a JSON-ready dict."""
    goal = np.asarray(s.goal_xy, dtype=np.float64)
    dist = np.linalg.norm(np.asarray(s.ee) - goal, axis=1)
    speed = np.linalg.norm(np.asarray(s.ee_vel), axis=1)
    ratio = np.max(np.abs(s.tau_cmd), axis=0) / np.asarray(s.torque_limits) if len(s.tau_cmd) else np.full(2, np.nan)
    ok = not s.sim_failed and dist.size > 0
    final_mm = float(1e3 * dist[-1]) if ok else None
    start_mm = float(1e3 * dist[0]) if dist.size else None
    out = {
        **_shape_scores(s),
        "final_dist_mm": final_mm,
        "start_dist_mm": start_mm,
        "converged": bool(ok and converged(dist, speed, s.dt, crit)),
        "diverged": bool(not ok or final_mm > max(start_mm, crit.diverge_floor_mm)),
        "sim_failed": bool(s.sim_failed),
        "max_torque_ratio": [float(r) if np.isfinite(r) else None for r in ratio],
        "saturated": bool(np.nanmax(ratio) > 1.0) if np.any(np.isfinite(ratio)) else False,
    }
    if s.lyapunov is not None:
        out.update(
            lyapunov_scores(s.lyapunov, crit, s.lyapunov_skip)
            if not s.sim_failed
            else {"lyapunov_max_rel_increase": None, "lyapunov_monotone": None}
        )
    return out


def bootstrap_median_ci(values, n_boot: int = 2000, level: float = 0.95, seed: int = 0) -> tuple[float, float, float]:
    """(median, lo, hi): percentile-bootstrap CI of the median of ``values`` (n,), seeded
    (``paired_stats.bootstrap_median_ci``). +inf entries stand for failures; empty input gives NaNs."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return float("nan"), float("nan"), float("nan")
    ci = paired_stats.bootstrap_median_ci(v, n_boot=n_boot, level=level, seed=seed)
    return ci.median, ci.lo, ci.hi


def _finite_or_none(x: float):
    return float(x) if np.isfinite(x) else None


def _median_block(records: list[dict], key: str, seed: int) -> dict:
    vals = [np.inf if r.get(key) is None else float(r[key]) for r in records]
    med, lo, hi = bootstrap_median_ci(vals, seed=seed)
    return {f"{key}_median": _finite_or_none(med), f"{key}_ci95": [_finite_or_none(lo), _finite_or_none(hi)]}


def aggregate(records: list[dict], seed: int = 0) -> dict:
    """Counts and medians (95 % bootstrap CI; failures count as +inf) over one group of records."""
    out = {
        "n": len(records),
        "converged": sum(bool(r["converged"]) for r in records),
        "diverged": sum(bool(r["diverged"]) for r in records),
        "sim_failed": sum(bool(r["sim_failed"]) for r in records),
        "saturated": sum(bool(r.get("saturated")) for r in records),
    }
    for key in ("nse_state", "nse_task", "path_rms_mm", "dtw_mm", "final_dist_mm"):
        out.update(_median_block(records, key, seed))
    judged = [r for r in records if r.get("lyapunov_monotone") is not None]
    if judged:
        conv = [r for r in judged if r["converged"]]
        out["lyapunov_monotone"] = sum(r["lyapunov_monotone"] for r in judged)
        out["lyapunov_checked"] = len(judged)
        out["lyapunov_monotone_converged"] = sum(r["lyapunov_monotone"] for r in conv)
        out["lyapunov_checked_converged"] = len(conv)
    return out
