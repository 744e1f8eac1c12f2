"""The plant section of the certificate: does V = φ(x)ᵀPφ(x) decrease on the REAL arm under the policy?

ρ(A_CL) < 1 and P − A_CLᵀPA_CL = Q ≻ 0 (Q = I, or the weight fitted in training,
:mod:`arm_imitation.learn.lyapunov_fit`) certify the *model*. This samples ``tube_samples`` states in a
stated tube around the demonstrations — end-effector position within ``tube_radius`` m (area-uniform
disc) of a uniformly chosen demo sample, end-effector velocity within ``tube_speed`` m/s (disc) of
the demo's velocity there, mapped to joints by IK on the demo's elbow branch — runs one control
period of the MuJoCo arm under the policy from each (:func:`arm_imitation.eval.plant_check.one_period`:
clipped torque, zero-order hold) and reports

* ``decrease_fraction``: the fraction of samples with V(x⁺) < V(x); ``passed``: it is at least
  ``pass_fraction``; ``worst_ratio`` / ``median_ratio``: of V(x⁺)/V(x) (None where a failed step
  makes it infinite);
* ``roa``: an estimated region of attraction, the sublevel set {V < c*} with c* the smallest V(x)
  among the samples where V did not decrease (none: no bound found): ``level`` c*,
  ``tube_fraction_inside`` and whether each evaluated demo's start lies inside;
* ``model_median_ratio`` / ``model_worst_ratio``: the same ratio for the model's own step
  V(A_CL φ(x)) / V(φ(x)) (< 1 by construction: the margin the model–plant gap must stay inside);
* ``by_radius``: the decrease fraction on the demo path (0 mm), in a 5 mm tube and in the stated one
  (speed bound scaled alike); ``cond_P``;
* ``rate_P``: the same test with another valid certificate of the same A_CL, P_γ − A_CLᵀP_γA_CL/γ² = I
  with γ = (1 + ρ(A_CL))/2, for which V(A_CL z) ≤ γ² V(z) for every z (a uniform decrease margin).
* ``demo_V``: per evaluated demo, V along the demonstration as recorded (no simulation): the largest
  rise over one period relative to its first value, max_t (V_{t+1} − V_t) / V_0, and the fraction of
  periods in which V rises. A policy that reproduced the demonstration exactly would see these rises
  along the arm too: they bound what imitation leaves of monotonicity.
"""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np

from arm_imitation.eval.config import TubeConfig
from arm_imitation.eval.plant_check import one_period
from arm_imitation.eval.scoring import Criteria, lyapunov_scores
from arm_imitation.task.kinematics import TwoLinkKinematics


def _disc(rng, radius: float, n: int) -> np.ndarray:
    r, th = radius * np.sqrt(rng.uniform(size=n)), rng.uniform(0, 2 * np.pi, size=n)
    return np.stack([r * np.cos(th), r * np.sin(th)], axis=1)


def sample_tube(plant, cases, cfg: TubeConfig) -> tuple[np.ndarray, np.ndarray]:
    """(q, qd) (n, 2) rad, rad/s in the tube around ``cases`` (samples outside the joint ranges dropped)."""
    rng = np.random.default_rng([cfg.tube_seed, 7])
    per, qs, qds = int(np.ceil(cfg.tube_samples / len(cases))), [], []
    lo, hi = plant.model.jnt_range[:, 0], plant.model.jnt_range[:, 1]
    for case in cases:
        idx = rng.integers(0, case.n_steps, size=per)
        y, yd = case.ee[idx] + _disc(rng, cfg.tube_radius, per), case.ee_vel[idx] + _disc(rng, cfg.tube_speed, per)
        kin = TwoLinkKinematics(plant.kin.l1, plant.kin.l2, elbow_sign=1 if case.q[0, 1] >= 0 else -1)
        q = kin.ik(y)
        q[:, 0] += np.round((case.q[idx, 0] - q[:, 0]) / (2 * np.pi)) * 2 * np.pi  # the demo's turn
        qd = kin.joint_velocities(q, yd)
        ok = np.all((q >= lo) & (q <= hi), axis=1) & np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(qd), axis=1)
        qs.append(q[ok])
        qds.append(qd[ok])
    return np.concatenate(qs)[: cfg.tube_samples], np.concatenate(qds)[: cfg.tube_samples]


def _num(x) -> float | None:
    """A JSON number: float(x), or None where it is not finite (a failed step's ratio is inf)."""
    return float(x) if np.isfinite(x) else None


def _quad(z: np.ndarray, P: np.ndarray) -> np.ndarray:
    return np.einsum("bi,ij,bj->b", z, P, z)


def decrease_fraction(P: np.ndarray, z0: np.ndarray, z1: np.ndarray) -> float:
    """Fraction of the steps z0 → z1 (n, N) with V(z1) < V(z0), V = zᵀPz (a failed, non-finite step: no)."""
    v0, v1 = _quad(z0, P), _quad(z1, P)
    return float(np.mean(np.isfinite(v1) & (v1 < v0)))


def _ratio(v0: np.ndarray, v1: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(v1), v1 / np.maximum(v0, 1e-300), np.inf)


def plant_steps(plant, policy, q, qd) -> tuple[np.ndarray, np.ndarray]:
    """Lifted states z (n, N) before and after one real control period (NaN rows where it failed)."""
    F = one_period(plant, policy, np.concatenate([q, qd], axis=1))
    return policy.lifted(q, qd), policy.lifted(F[:, :2], F[:, 2:])


def _rate_P(A_cl: np.ndarray, z0, z1) -> dict | None:
    from arm_imitation.errors import StabilityError
    from arm_imitation.koopman.converse import lyapunov_P

    gamma = 0.5 * (1.0 + float(np.max(np.abs(np.linalg.eigvals(A_cl)))))
    try:
        P = lyapunov_P(A_cl / gamma)
    except (StabilityError, np.linalg.LinAlgError):
        return None
    w0, w1 = _quad(z0, P), _quad(z1, P)
    ok = np.isfinite(w1) & (w1 < w0)
    return {
        "gamma": gamma,
        "decrease_fraction": float(np.mean(ok)),
        "median_ratio": _num(np.median(_ratio(w0, w1))),
        "cond_P": _num(np.linalg.cond(P)),
    }


def _by_radius(plant, policy, cases, cfg: TubeConfig, stated: float) -> dict:
    out = {}
    for r in (0.0, 0.005):
        sub = replace(
            cfg,
            tube_samples=max(64, cfg.tube_samples // 4),
            tube_radius=r,
            tube_seed=cfg.tube_seed + 1,
            tube_speed=cfg.tube_speed * r / cfg.tube_radius if cfg.tube_radius else 0.0,
        )
        out[f"{1e3 * r:g}mm"] = decrease_fraction(
            policy.P, *plant_steps(plant, policy, *sample_tube(plant, cases, sub))
        )
    out[f"{1e3 * cfg.tube_radius:g}mm"] = stated
    return out


def _roa(v0: np.ndarray, dec: np.ndarray, policy, cases) -> dict:
    level = float(np.min(v0[~dec])) if np.any(~dec) else np.inf
    starts = [float(policy.lyapunov(c.q[:1], c.qd[:1])[0]) for c in cases]
    return {
        "level": level if np.isfinite(level) else None,
        "tube_fraction_inside": float(np.mean(v0 < level)),
        "demo_starts_inside": [bool(v < level) for v in starts],
    }


def _demo_V(policy, cases) -> list[dict]:
    """``demo_V`` of the module docstring: one record per case."""
    out = []
    for c in cases:
        v = policy.lyapunov(c.q, c.qd)
        rise = lyapunov_scores(v, Criteria())["lyapunov_max_rel_increase"]
        out.append({"demo": c.index, "max_rel_increase": rise, "rising_fraction": float(np.mean(np.diff(v) > 0))})
    return out


def plant_certificate(plant, policy, cases, cfg: TubeConfig | None = None) -> dict:
    """JSON-ready plant section of the certificate of an M2 ``policy`` on ``plant`` around the demo
    cases ``cases`` (see the module docstring); ``passed`` None for a policy without P."""
    if getattr(policy, "P", None) is None:
        return {"passed": None, "reason": "the policy has no Lyapunov matrix P"}
    cfg = TubeConfig() if cfg is None else cfg
    q, qd = sample_tube(plant, cases, cfg)
    z0, z1 = plant_steps(plant, policy, q, qd)
    v0, v1 = _quad(z0, policy.P), _quad(z1, policy.P)
    dec, ratio = np.isfinite(v1) & (v1 < v0), _ratio(v0, v1)
    A_cl = np.asarray(policy.certificate["A_CL"], dtype=np.float64)
    model = _ratio(v0, _quad(z0 @ A_cl.T, policy.P))
    frac = float(np.mean(dec))
    return {
        "n_samples": int(len(q)),
        "tube": asdict(cfg),
        "decrease_fraction": frac,
        "worst_ratio": _num(np.max(ratio)),
        "median_ratio": _num(np.median(ratio)),
        "model_median_ratio": _num(np.median(model)),
        "model_worst_ratio": _num(np.max(model)),
        "by_radius": _by_radius(plant, policy, cases, cfg, frac),
        "rate_P": _rate_P(A_cl, z0, z1),
        "cond_P": _num(np.linalg.cond(policy.P)),
        "roa": _roa(v0, dec, policy, cases),
        "demo_V": _demo_V(policy, cases),
        "passed": bool(frac >= cfg.pass_fraction),
    }
