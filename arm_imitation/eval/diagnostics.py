"""Evaluation diagnostics: the model's own closed loop against the plant's, failure classes, the expert row.

Per rollout (fields added to every evaluation record; no existing score changes):

* ``model_nse_state`` / ``model_nse_task`` (M2): the model's own closed-loop prediction from the
  rollout's start, x̂_t = φ_L(A_CLᵗ φ(x_0)), scored against the demo like the plant rollout (learner
  state / end-effector state [y − y_goal, ẏ]); ``model_vs_plant_nse_state`` scores the plant rollout
  against that prediction: how much of the error is the model's and how much the model–plant gap;
* ``failure_class``: "converged", else the first that applies of "diverged" (the simulation failed or
  the rollout ends farther from the goal than it started, :class:`~arm_imitation.eval.scoring.Criteria`),
  "saturated" (the commanded torque exceeds a limit in the final window: clipping changes the closed
  loop), "offset_at_rest" (at rest in the final window within ``STALL_MM`` (20 mm) of the goal),
  "stalled_away" (at rest farther away), "oscillating" (still moving in the final window);
  ``saturated_frac``: the fraction of samples whose commanded torque exceeds a limit;
* ``end_vs_expert_mm``: end-effector distance at the last sample from where the expert row's same
  rollout ends (for ``mismatch``: from where the expert settles on the mismatched arm).

The expert row: the recording's computed-torque expert with the evaluated demo's time-indexed
reference (:class:`~arm_imitation.sim.labeller.TimeIndexedExpert`) run through exactly the same
lock-step batch and scored the same way (:func:`run_expert`).
"""

from __future__ import annotations

import numpy as np

from arm_imitation.eval.scoring import Criteria, nse, task_state
from arm_imitation.learn.handover import HANDOVER_REASONS

FAILURE_CLASSES = ("converged", "diverged", "saturated", "offset_at_rest", "stalled_away", "oscillating")
STALL_MM = 20.0
"""mm: at rest within this distance of the goal is an offset at rest, farther away a stall."""


def failure_class(score: dict, dist_m, speed_m_s, tau_cmd, limits, dt: float, crit: Criteria) -> str:
    """One of FAILURE_CLASSES for a scored rollout: distance to the goal (T,) m, end-effector speed
    (T,) m/s, commanded torque (T, 2) N·m, torque limits (2,) N·m, control period dt s."""
    if score.get("converged"):
        return "converged"
    if score.get("diverged") or score.get("sim_failed") or len(dist_m) == 0:
        return "diverged"
    w = max(1, int(round(crit.window_s / dt)))
    if np.any(np.abs(tau_cmd[-w:]) > limits):
        return "saturated"
    if np.max(speed_m_s[-w:]) * 1e3 <= crit.rest_speed_mm_s:
        return "offset_at_rest" if dist_m[-1] * 1e3 <= STALL_MM else "stalled_away"
    return "oscillating"


def _task_of_state(policy, plant, x: np.ndarray) -> np.ndarray:
    """End-effector state [y − y_goal, ẏ] (T, 4) of learner states x (T, 4)."""
    if policy.state_space == "task":
        return x
    ee, ee_vel = plant.ee(x[:, :2] + plant.q_goal, x[:, 2:])
    return task_state(ee, ee_vel, plant.goal_xy)


def _model_fields(policy, plant, case, pred: np.ndarray, x_plant: np.ndarray | None) -> dict:
    """model_nse_state / model_nse_task / model_vs_plant_nse_state of one prediction (T, 4)."""
    if not np.all(np.isfinite(pred)):
        return {"model_nse_state": None, "model_nse_task": None, "model_vs_plant_nse_state": None}
    x_ref = policy.state(case.q, case.qd)
    return {
        "model_nse_state": nse(pred, x_ref),
        "model_nse_task": nse(_task_of_state(policy, plant, pred), task_state(case.ee, case.ee_vel, plant.goal_xy)),
        "model_vs_plant_nse_state": None if x_plant is None else nse(x_plant, pred),
    }


def _predictions(res, case, policy) -> np.ndarray | None:
    x0 = policy.state(res.q[:, 0], res.qd[:, 0])
    return policy.predict(x0, case.n_steps) if np.all(np.isfinite(x0)) else None


def _end_fields(res, expert, i: int, goal) -> dict:
    T = res.q.shape[1]
    done, expert_done = int(res.fail_step[i]) == T, int(expert.fail_step[i]) == T
    return {
        "end_vs_expert_mm": float(1e3 * np.linalg.norm(res.ee[i, -1] - expert.ee[i, -1]))
        if done and expert_done
        else None,
        "expert_final_dist_mm": float(1e3 * np.linalg.norm(expert.ee[i, -1] - goal)) if expert_done else None,
    }


def rollout_diagnostics(res, case, policy, plant, scores: list[dict], crit: Criteria, expert=None) -> list[dict]:
    """Diagnostic fields per rollout of ``res`` (see the module docstring); ``expert``: the expert
    row's RolloutResult of the same batch (or None)."""
    pred, T, out = _predictions(res, case, policy), case.n_steps, []
    for i, sc in enumerate(scores):
        n = int(res.fail_step[i])
        dist = np.linalg.norm(res.ee[i, :n] - plant.goal_xy, axis=1)
        speed = np.linalg.norm(res.ee_vel[i, :n], axis=1)
        cmd = res.tau_cmd[i, :n]
        row = {
            "failure_class": failure_class(sc, dist, speed, cmd, plant.torque_limits, res.dt, crit),
            "saturated_frac": float(np.mean(np.any(np.abs(cmd) > plant.torque_limits, axis=1))) if n else None,
        }
        if pred is not None:
            x_plant = policy.state(res.q[i, :T], res.qd[i, :T]) if n >= T else None
            row.update(_model_fields(policy, plant, case, pred[i], x_plant))
        if expert is not None:
            row.update(_end_fields(res, expert, i, plant.goal_xy))
        out.append(row)
    return out


def run_expert(plant, batch, recorded, threads: int = 1):
    """The expert row: the :class:`~arm_imitation.data.replay.RecordedExpert` ``recorded`` tracking its
    path reference through ``batch`` (the evaluated policy's lock-step batch); a RolloutResult."""
    from arm_imitation.sim.engine import EngineConfig, simulate
    from arm_imitation.sim.labeller import ExpertLabeller, TimeIndexedExpert

    policy = TimeIndexedExpert(ExpertLabeller(recorded.expert, recorded.path_ref))
    return simulate(plant, policy, batch, EngineConfig(threads=threads, lyapunov=False))


def _median(values) -> float | None:
    v = [np.inf if x is None else float(x) for x in values]
    m = float(np.median(v)) if v else np.inf
    return m if np.isfinite(m) else None


def aggregate_diagnostics(records: list[dict], tol_mm: float = 5.0) -> dict:
    """Failure-class counts, model-NSE medians (a missing value counts as inf) and the expert-relative
    end distances (median, and how many end within ``tol_mm`` of the expert) over one group of records;
    ``handovers``: how many rollouts the handover supervisor handed to the goal regulator, and
    ``handover_reasons`` how many for each reason (:data:`~arm_imitation.learn.handover.HANDOVER_REASONS`)."""
    out = {"failure_classes": {c: sum(r.get("failure_class") == c for r in records) for c in FAILURE_CLASSES}}
    for key in ("model_nse_state", "model_nse_task", "model_vs_plant_nse_state"):
        if any(key in r for r in records):
            out[f"{key}_median"] = _median([r.get(key) for r in records])
    if any("handover_step" in r for r in records):
        out["handovers"] = sum(r.get("handover_step", -1) >= 0 for r in records)
        reasons = [r.get("handover_reason") for r in records]
        out["handover_reasons"] = {why: reasons.count(why) for why in HANDOVER_REASONS if why in reasons}
    ends = [r.get("end_vs_expert_mm") for r in records if "end_vs_expert_mm" in r]
    if ends:
        out["end_vs_expert_mm_median"] = _median(ends)
        out["within_tol_of_expert"] = sum(e is not None and e <= tol_mm for e in ends)
    return out
