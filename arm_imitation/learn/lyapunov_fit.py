"""The certificate's Lyapunov weight fitted on the arm after training (M2, ``--lyapunov-q plant``).

Two sets of real steps of the MuJoCo arm under the trained policy, both from the *training* demos
only (never the validation or held-out demos):

* ``tube``: states drawn in the certificate's stated tube (:class:`~arm_imitation.eval.config.TubeConfig`:
  end-effector within 20 mm and 0.05 m/s of a demo sample) with the seed :data:`SEED` (the
  evaluation's tube uses seeds 0 and 1), one control period from each
  (:func:`arm_imitation.eval.plant_certificate.plant_steps`);
* ``rollouts`` (with ``starts`` or ``pushes`` > 0): the closed loop on the arm from each training
  demo's start, ``starts − 1`` perturbed starts (the evaluation's disc) and ``pushes`` pushes (the
  evaluation's size), seed :data:`SEED`, every consecutive pair of states of each rollout outside
  the pushes.

The weight Q of P − A_CLᵀ P A_CL = Q is chosen on both, each set weighing the same
(:func:`arm_imitation.koopman.lyapunov_weight.fit_weight`). With the solver "lp", the convex program
of :mod:`arm_imitation.koopman.lyapunov_lp` then asks V to be monotone along each whole rollout and
to fall on the tube's steps, and its Q is kept only where it makes V monotone along more training
rollouts while V still falls on the tube as the certificate requires. The policy's torque does not
change; only V = φ(x)ᵀ P φ(x), its certificate and what reads V do.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from arm_imitation.eval.config import TubeConfig
from arm_imitation.eval.plant_certificate import decrease_fraction, plant_steps, sample_tube
from arm_imitation.eval.records import push_skip
from arm_imitation.eval.scenarios import ScenarioConfig, build_batch
from arm_imitation.eval.scoring import Criteria, lyapunov_scores
from arm_imitation.koopman.converse import lyapunov_P
from arm_imitation.koopman.lyapunov_lp import LPFitConfig, fit_weight_lp
from arm_imitation.koopman.lyapunov_weight import WeightFitConfig, fit_weight
from arm_imitation.learn.deploy import numpy_policy
from arm_imitation.sim.engine import EngineConfig, simulate

SEED = 11


@dataclass(frozen=True)
class FitSets:
    """What the Lyapunov weight is fitted on (module docstring): ``samples`` tube states, rollouts from
    ``starts`` starts (0: none) and ``pushes`` pushed rollouts per training demo; ``solver`` "adam"
    (:func:`~arm_imitation.koopman.lyapunov_weight.fit_weight`) or "lp"
    (:func:`~arm_imitation.koopman.lyapunov_lp.fit_weight_lp`, from the adam fit); eps: λmin(Q) N."""

    samples: int = 1024
    starts: int = 5
    pushes: int = 0
    solver: str = "adam"
    eps: float = 1e-4


def training_rollouts(plant, policy, cases, sets: FitSets, extra_time: float = 1.5) -> list[tuple]:
    """Per rollout of the policy on the arm from each case's start, ``starts − 1`` perturbed starts and
    ``pushes`` pushes (the evaluation's disc and push size, seed :data:`SEED`), the demo's duration
    plus ``extra_time`` s: lifted states z (T, N) and keep (T − 1,) bool, False at the steps while a
    push acts (they are not judged)."""
    cfg = ScenarioConfig(
        n_perturbed=max(sets.starts - 1, 0), n_pushes=sets.pushes, mismatch=(), extra_time=extra_time, seed=SEED
    )
    scenarios = ("nominal",) + (("perturbed",) if sets.starts > 1 else ()) + (("pushes",) if sets.pushes else ())
    out = []
    for case in cases:
        batch = build_batch(plant, case, scenarios, cfg, "lyapunov")
        res = simulate(plant, policy, batch, EngineConfig(threads=1, lyapunov=False))
        for i in range(len(res.names)):
            n = int(res.fail_step[i])
            z = policy.lifted(res.q[i, :n], res.qd[i, :n])
            skip = push_skip(batch.pushes[i] if batch.pushes is not None else None, n)
            out.append((z, np.ones(max(n - 1, 0), bool) if skip is None else ~skip))
    return out


def rollout_pairs(rollouts) -> tuple[np.ndarray, np.ndarray]:
    """Every consecutive pair (z_t, z_{t+1}) (n, N) of the rollouts (for the single-step fit)."""
    return np.concatenate([z[:-1] for z, _ in rollouts]), np.concatenate([z[1:] for z, _ in rollouts])


def fit_lyapunov(model, config: dict, plant, cases, sets: FitSets) -> dict:
    """Fit and store the Lyapunov weight of model 0 (an M2 with ``lyapunov='fitted'``) on ``sets`` of
    the training demo cases ``cases`` (see the module docstring); returns metrics.json's record: per
    set, its steps and the fraction of them on which V fell with Q = I and with the fitted Q; for the
    rollouts also the fraction along which V is monotone (the evaluation's verdict);
    the solver whose Q was kept ("lp" only where it :func:`_improves` on the adam fit); λmin(Q); the time."""
    t0 = time.perf_counter()
    policy = numpy_policy(config, model)
    tube = TubeConfig(tube_samples=sets.samples, tube_seed=SEED)
    steps = {"tube": plant_steps(plant, policy, *sample_tube(plant, cases, tube))}
    rollouts = training_rollouts(plant, policy, cases, sets) if sets.starts > 0 or sets.pushes > 0 else []
    if rollouts:
        steps["rollouts"] = rollout_pairs(rollouts)
    A_cl = model.matrices()[3][0].detach().numpy()
    Q = fit_weight(A_cl, list(steps.values()), WeightFitConfig(eps=sets.eps))
    kept = "adam"
    if sets.solver == "lp" and rollouts:
        Q_lp = fit_weight_lp(A_cl, rollouts, [steps["tube"]], lyapunov_P(A_cl, Q), LPFitConfig(eps=sets.eps))
        if _improves(lyapunov_P(A_cl, Q_lp), lyapunov_P(A_cl, Q), steps["tube"], rollouts, tube.pass_fraction):
            Q, kept = Q_lp, "lp"
    model.set_lyapunov_weight(torch.from_numpy(Q)[None])
    P_I, P_Q = lyapunov_P(A_cl), lyapunov_P(A_cl, Q)
    record = {
        name: {
            "steps": len(a),
            "decrease_identity": decrease_fraction(P_I, a, b),
            "decrease": decrease_fraction(P_Q, a, b),
        }
        for name, (a, b) in steps.items()
    }
    if rollouts:
        record["rollouts"]["monotone"] = _monotone_count(P_Q, rollouts) / len(rollouts)
    return {**record, "solver": kept, "Q_min_eig": float(np.linalg.eigvalsh(Q)[0]), "wall_s": time.perf_counter() - t0}


def _improves(P_new, P_old, tube, rollouts, pass_fraction: float) -> bool:
    """Whether P_new makes V monotone along more of the training rollouts than P_old while V still
    falls on at least min(pass_fraction, P_old's fraction) of the training tube's steps."""
    floor = min(pass_fraction, decrease_fraction(P_old, *tube))
    more = _monotone_count(P_new, rollouts) > _monotone_count(P_old, rollouts)
    return more and decrease_fraction(P_new, *tube) >= floor


def _monotone_count(P: np.ndarray, rollouts) -> int:
    """How many rollouts (z, keep) V = zᵀPz is monotone along (the evaluation's verdict, unjudged
    steps skipped)."""
    verdicts = [lyapunov_scores(np.einsum("ti,ij,tj->t", z, P, z), Criteria(), ~keep) for z, keep in rollouts]
    return sum(bool(v["lyapunov_monotone"]) for v in verdicts)
