"""Score records of one lock-step batch: one JSON-ready dict per rollout (the rows of metrics.json)."""

from __future__ import annotations

import numpy as np

from arm_imitation.eval.scenarios import DemoCase
from arm_imitation.eval.scoring import Criteria, ScoreInput, score
from arm_imitation.sim.engine import RolloutResult


def push_skip(push, n: int) -> np.ndarray | None:
    """(n − 1,) True for the steps k whose V change a push acts on (periods start .. start + n_steps − 1)."""
    if push is None or n < 2:
        return None
    k = np.arange(n - 1)
    return (k >= push.start_step) & (k < push.start_step + push.n_steps)


def score_rows(res: RolloutResult, case: DemoCase, lr, crit: Criteria, pushes=None) -> list[dict]:
    """One score dict per rollout of ``res`` against ``case`` (pushes (B,) Push or None, optional);
    ``lr``: the run (its ``policy.state`` maps joints to the learner's state, its ``plant`` the goal
    and limits)."""
    x_ref = lr.policy.state(case.q, case.qd)
    m2 = getattr(lr.policy, "method", "") == "m2" and res.lyapunov is not None
    out = []
    for i in range(len(res.names)):
        n = int(res.fail_step[i])
        skip = push_skip(pushes[i] if pushes is not None else None, n)
        s = ScoreInput(
            x=lr.policy.state(res.q[i, :n], res.qd[i, :n]) if n else np.zeros((0, 4)),
            x_ref=x_ref,
            ee=res.ee[i, :n],
            ee_vel=res.ee_vel[i, :n],
            ee_ref=case.ee,
            ee_vel_ref=case.ee_vel,
            goal_xy=lr.plant.goal_xy,
            tau_cmd=res.tau_cmd[i, :n],
            torque_limits=lr.plant.torque_limits,
            dt=res.dt,
            sim_failed=bool(res.failed[i]),
            lyapunov=res.lyapunov[i, :n] if m2 else None,
            lyapunov_skip=skip,
        )
        out.append(score(s, crit))
    return out


def rollout_records(res: RolloutResult, scores: list[dict], batch, lr, label: str, case: DemoCase) -> list[dict]:
    """The records of ``res`` with their ``scores``: what each rollout was (name, scenario, start,
    push, mismatch), whose (label, run, shape, variant, seed of ``lr``) and how long it took."""
    rows = []
    for i, sc in enumerate(scores):
        meta = batch.meta[i] if batch.meta is not None else {}
        rows.append(
            {
                "name": res.names[i],
                "scenario": res.scenario[i],
                "label": label,
                "run": str(lr.run_dir),
                "shape": lr.shape,
                "variant": lr.variant,
                "seed": lr.seed,
                "demo": case.index,
                **sc,
                "fail_reason": res.fail_reason[i] or None,
                "n_samples": int(res.fail_step[i]),
                "start_q": batch.q0[i].tolist(),
                "push": meta.get("push"),
                "mismatch": meta.get("mismatch"),
                "wall_time_s": res.wall_time_s / len(scores),
                "batch_wall_time_s": res.wall_time_s,
            }
        )
    return rows
