"""The certificate's Lyapunov weight fitted on the arm after training (M2, ``--lyapunov-q plant``).

Two sets of real steps of the MuJoCo arm under the trained policy, both from the *training* demos
only (never the validation or held-out demos):

* ``tube``: states drawn in the certificate's stated tube (:class:`~arm_imitation.eval.config.TubeConfig`:
  end-effector within 20 mm and 0.05 m/s of a demo sample) with the seed :data:`SEED` (the
  evaluation's tube uses seeds 0 and 1), one control period from each
  (:func:`arm_imitation.eval.plant_certificate.plant_steps`);
* ``rollouts`` (with ``rollout_starts`` > 0): the closed loop on the arm from each training demo's
  start and ``rollout_starts − 1`` perturbed starts (the evaluation's disc, seed :data:`SEED`), every
  consecutive pair of states of each rollout.

The weight Q of P − A_CLᵀ P A_CL = Q is chosen on both, each set weighing the same
(:func:`arm_imitation.koopman.lyapunov_weight.fit_weight`). The policy's torque does not change; only
V = φ(x)ᵀ P φ(x), its certificate and what reads V do.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from arm_imitation.eval.config import TubeConfig
from arm_imitation.eval.plant_certificate import decrease_fraction, plant_steps, sample_tube
from arm_imitation.eval.scenarios import ScenarioConfig, build_batch
from arm_imitation.koopman.converse import lyapunov_P
from arm_imitation.koopman.lyapunov_weight import WeightFitConfig, fit_weight
from arm_imitation.learn.deploy import numpy_policy
from arm_imitation.sim.engine import EngineConfig, simulate

SEED = 11


def rollout_steps(plant, policy, cases, starts: int, extra_time: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """Lifted (z_t, z_{t+1}) (n, N) of every step of the policy's rollouts on the arm from each case's
    start and ``starts − 1`` perturbed starts, the demo's duration plus ``extra_time`` s."""
    cfg = ScenarioConfig(n_perturbed=starts - 1, n_pushes=0, mismatch=(), extra_time=extra_time, seed=SEED)
    scenarios = ("nominal", "perturbed") if starts > 1 else ("nominal",)
    z0, z1 = [], []
    for case in cases:
        res = simulate(
            plant, policy, build_batch(plant, case, scenarios, cfg, "lyapunov"), EngineConfig(threads=1, lyapunov=False)
        )
        for i in range(len(res.names)):
            n = int(res.fail_step[i])
            z = policy.lifted(res.q[i, :n], res.qd[i, :n])
            z0.append(z[:-1])
            z1.append(z[1:])
    return np.concatenate(z0), np.concatenate(z1)


def fit_lyapunov(model, config: dict, plant, cases, samples: int, starts: int, eps: float) -> dict:
    """Fit and store the Lyapunov weight of model 0 (an M2 with ``lyapunov='fitted'``) on ``samples``
    tube states and the rollouts from ``starts`` starts per training demo case in ``cases`` (see the
    module docstring); returns metrics.json's record: per set, its steps and the fraction of them on
    which V fell with Q = I and with the fitted Q; λmin(Q); the time."""
    t0 = time.perf_counter()
    policy = numpy_policy(config, model)
    tube = TubeConfig(tube_samples=samples, tube_seed=SEED)
    sets = {"tube": plant_steps(plant, policy, *sample_tube(plant, cases, tube))}
    if starts > 0:
        sets["rollouts"] = rollout_steps(plant, policy, cases, starts)
    A_cl = model.matrices()[3][0].detach().numpy()
    Q = fit_weight(A_cl, list(sets.values()), WeightFitConfig(eps=eps))
    model.set_lyapunov_weight(torch.from_numpy(Q)[None])
    P_I, P_Q = lyapunov_P(A_cl), lyapunov_P(A_cl, Q)
    record = {
        name: {
            "steps": len(a),
            "decrease_identity": decrease_fraction(P_I, a, b),
            "decrease": decrease_fraction(P_Q, a, b),
        }
        for name, (a, b) in sets.items()
    }
    return {**record, "Q_min_eig": float(np.linalg.eigvalsh(Q)[0]), "wall_s": time.perf_counter() - t0}
