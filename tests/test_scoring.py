"""Scoring maths: NSE, DTW against a brute-force O(T^2) implementation, convergence, aggregates."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.eval.scoring import (
    Criteria,
    ScoreInput,
    aggregate,
    bootstrap_median_ci,
    converged,
    dtw_distance,
    dtw_per_sample_mm,
    lyapunov_scores,
    nse,
    path_rms_mm,
    score,
    task_state,
)


def brute_dtw(a: np.ndarray, b: np.ndarray) -> float:
    """sqrt(min over monotone warping paths of Σ |a_i − b_j|²), by the textbook O(T1 T2) recursion."""
    n, m = len(a), len(b)
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            c = float(np.sum((a[i - 1] - b[j - 1]) ** 2))
            D[i, j] = c + min(D[i - 1, j], D[i, j - 1], D[i - 1, j - 1])
    return float(np.sqrt(D[n, m]))


def test_nse_identities():
    rng = np.random.default_rng(0)
    ref = rng.standard_normal((50, 4))
    assert nse(ref, ref) == 0.0
    assert nse(np.zeros_like(ref), ref) == pytest.approx(1.0, abs=1e-15)
    assert nse(1.3 * ref, ref) == pytest.approx(0.09, rel=1e-12)
    longer = np.vstack([ref, 1e6 * np.ones((10, 4))])  # samples past the reference's horizon are ignored
    assert nse(longer, ref) == 0.0
    with pytest.raises(DataShapeError):
        nse(ref[:10], ref)
    with pytest.raises(DataShapeError):
        nse(ref, np.zeros((50, 4)))


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 12), m=st.integers(1, 12), d=st.integers(1, 3), seed=st.integers(0, 10_000))
def test_dtw_matches_brute_force(n, m, d, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.standard_normal((n, d)), rng.standard_normal((m, d))
    assert dtw_distance(a, b) == pytest.approx(brute_dtw(a, b), rel=1e-12, abs=1e-12)


def test_dtw_per_sample_offset_warp_and_identity():
    t = np.linspace(0, 1, 40)
    path = np.stack([np.cos(3 * t), np.sin(2 * t)], axis=1)
    assert dtw_per_sample_mm(path, path) == 0.0
    # a constant offset of 2 mm: every warping path pays at least 2 mm per sample of the reference
    assert dtw_per_sample_mm(path + [0.002, 0.0], path) == pytest.approx(2.0, rel=1e-9)
    # the same path traversed with pauses: DTW sees no error although the time-aligned RMS does
    slow = np.repeat(path, 2, axis=0)
    assert dtw_per_sample_mm(slow, path) == pytest.approx(0.0, abs=1e-12)
    assert path_rms_mm(slow, path) > 10.0


def test_task_state_and_path_rms():
    ee = np.array([[1.0, 2.0], [3.0, 4.0]])
    ts = task_state(ee, 10 * ee, [1.0, 1.0])
    np.testing.assert_array_equal(ts, [[0, 1, 10, 20], [2, 3, 30, 40]])
    assert path_rms_mm(ee + [0.0, 0.003], ee) == pytest.approx(3.0)


def test_converged_window_and_rest():
    crit = Criteria()
    dt, T = 0.05, 60
    dist, speed = np.full(T, 0.004), np.zeros(T)
    assert converged(dist, speed, dt, crit)
    assert not converged(np.full(T, 0.006), speed, dt, crit)
    moving = speed.copy()
    moving[-3] = 0.01  # 10 mm/s inside the last 0.5 s
    assert not converged(dist, moving, dt, crit)
    early = dist.copy()
    early[-12] = 0.1  # before the final 0.5 s window (11 samples): ignored
    assert converged(early, speed, dt, crit)
    early[-11] = 0.1
    assert not converged(early, speed, dt, crit)
    with pytest.raises(ConfigError):
        Criteria(tol_mm=-1)


def test_lyapunov_monotone_tolerance():
    crit = Criteria(lyapunov_rtol=1e-3)
    v = np.exp(-np.arange(20.0))
    out = lyapunov_scores(v, crit)
    assert out["lyapunov_monotone"] and out["lyapunov_max_rel_increase"] < 0
    bumped = v.copy()
    bumped[5] = bumped[4] + 0.01
    out = lyapunov_scores(bumped, crit)
    assert not out["lyapunov_monotone"]
    assert out["lyapunov_max_rel_increase"] == pytest.approx(0.01, rel=1e-9)
    skip = np.zeros(19, dtype=bool)
    skip[4] = True  # the rise from sample 4 to 5 happens while a push acts: not judged
    assert lyapunov_scores(bumped, crit, skip)["lyapunov_monotone"]


def _input(ee, ee_ref, goal, **kw):
    T = len(ee)
    vel = np.gradient(ee, 0.05, axis=0)
    vel_ref = np.gradient(ee_ref, 0.05, axis=0)
    x = np.concatenate([ee - goal, vel], axis=1)
    x_ref = np.concatenate([ee_ref - goal, vel_ref], axis=1)
    base = dict(
        x=x,
        x_ref=x_ref,
        ee=ee,
        ee_vel=vel,
        ee_ref=ee_ref,
        ee_vel_ref=vel_ref,
        goal_xy=np.asarray(goal),
        tau_cmd=np.tile([4.0, -3.3], (T, 1)),
        torque_limits=np.array([8.0, 3.0]),
        dt=0.05,
    )
    base.update(kw)
    return ScoreInput(**base)


def test_score_record_converged_and_diverged():
    goal = np.array([0.3, 0.15])
    s = np.linspace(0, 1, 40)[:, None] ** 0.5
    ref = goal + (1 - s) * np.array([-0.1, 0.05])
    ref = np.vstack([ref, np.repeat(goal[None], 20, axis=0)])
    rec = score(_input(ref, ref, goal))
    assert rec["nse_state"] == 0 and rec["nse_task"] == 0 and rec["dtw_mm"] == 0 and rec["path_rms_mm"] == 0
    assert rec["converged"] and not rec["diverged"] and rec["final_dist_mm"] == pytest.approx(0, abs=1e-9)
    assert rec["max_torque_ratio"] == pytest.approx([0.5, 1.1]) and rec["saturated"]
    away = ref[::-1].copy()  # starts at the goal, ends 112 mm away
    assert score(_input(away, ref, goal))["diverged"]
    failed = score(_input(ref[:10], ref, goal, sim_failed=True))
    assert failed["diverged"] and failed["sim_failed"] and not failed["converged"]
    assert failed["nse_task"] is None and failed["final_dist_mm"] is None


def test_bootstrap_ci_properties():
    rng = np.random.default_rng(3)
    v = rng.lognormal(size=41)
    med, lo, hi = bootstrap_median_ci(v, seed=7)
    assert med == np.median(v) and lo <= med <= hi
    assert bootstrap_median_ci(v, seed=7) == (med, lo, hi)  # seeded: reproducible
    assert bootstrap_median_ci([2.0] * 5) == (2.0, 2.0, 2.0)
    assert bootstrap_median_ci([1.0, np.inf, np.inf])[0] == np.inf
    assert all(np.isnan(bootstrap_median_ci([])))


def test_aggregate_counts_and_failures_rank_worst():
    recs = [
        {"converged": True, "diverged": False, "sim_failed": False, "nse_task": 0.1, "nse_state": 0.2},
        {"converged": False, "diverged": True, "sim_failed": True, "nse_task": None, "nse_state": None},
        {"converged": True, "diverged": False, "sim_failed": False, "nse_task": 0.3, "nse_state": 0.4},
    ]
    agg = aggregate(recs)
    assert (agg["n"], agg["converged"], agg["diverged"], agg["sim_failed"]) == (3, 2, 1, 1)
    assert agg["nse_task_median"] == 0.3  # the failure counts as +inf, so the median is the larger value
    assert aggregate(recs[1:2])["nse_task_median"] is None
    assert "lyapunov_checked" not in agg  # no rollout carried a verdict


def test_aggregate_counts_monotone_rollouts_of_all_and_of_converged():
    verdicts = [(True, True), (True, False), (False, True), (False, False), (True, None)]
    recs = [
        {
            "converged": c,
            "diverged": not c,
            "sim_failed": False,
            "nse_task": 0.1,
            "nse_state": 0.1,
            "lyapunov_monotone": m,
        }
        for c, m in verdicts
    ]
    agg = aggregate(recs)
    assert (agg["lyapunov_monotone"], agg["lyapunov_checked"]) == (2, 4)
    assert (agg["lyapunov_monotone_converged"], agg["lyapunov_checked_converged"]) == (1, 2)
