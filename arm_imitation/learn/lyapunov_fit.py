"""The certificate's Lyapunov weight fitted on the arm after training (M2, ``--lyapunov-q plant``).

States are drawn in the certificate's stated tube (:class:`~arm_imitation.eval.config.TubeConfig`:
end-effector within 20 mm and 0.05 m/s of a demo sample) around the *training* demos only (never
the validation or held-out demos), with the seed :data:`TUBE_SEED` (the evaluation's tube uses
seeds 0 and 1). One control period of the MuJoCo arm under the trained policy runs from each
(:func:`arm_imitation.eval.plant_certificate.plant_steps`), and the weight Q of
P − A_CLᵀ P A_CL = Q is chosen on these steps (:func:`arm_imitation.koopman.lyapunov_weight.fit_weight`).
The policy's torque does not change; only V = φ(x)ᵀ P φ(x), its certificate and what reads V do.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from arm_imitation.eval.config import TubeConfig
from arm_imitation.eval.plant_certificate import plant_steps, sample_tube
from arm_imitation.koopman.converse import lyapunov_P
from arm_imitation.koopman.lyapunov_weight import WeightFitConfig, fit_weight
from arm_imitation.learn.deploy import numpy_policy

TUBE_SEED = 11


def _decrease(P: np.ndarray, z0: np.ndarray, z1: np.ndarray) -> float:
    v0, v1 = (np.einsum("bi,ij,bj->b", z, P, z) for z in (z0, z1))
    return float(np.mean(np.isfinite(v1) & (v1 < v0)))


def fit_lyapunov(model, config: dict, plant, cases, samples: int, eps: float) -> dict:
    """Fit and store the Lyapunov weight of model 0 (an M2 with ``lyapunov='fitted'``) on ``samples``
    tube states around the training demo cases ``cases``; returns metrics.json's record: the
    samples, the fraction of them on which V fell with Q = I and with the fitted Q, and the time."""
    t0 = time.perf_counter()
    policy = numpy_policy(config, model)
    z0, z1 = plant_steps(
        plant, policy, *sample_tube(plant, cases, TubeConfig(tube_samples=samples, tube_seed=TUBE_SEED))
    )
    A_cl = model.matrices()[3][0].detach().numpy()
    Q = fit_weight(A_cl, z0, z1, WeightFitConfig(eps=eps))
    model.set_lyapunov_weight(torch.from_numpy(Q)[None])
    return {
        "samples": len(z0),
        "decrease_fraction_identity": _decrease(lyapunov_P(A_cl), z0, z1),
        "decrease_fraction": _decrease(lyapunov_P(A_cl, Q), z0, z1),
        "Q_min_eig": float(np.linalg.eigvalsh(Q)[0]),
        "wall_s": time.perf_counter() - t0,
    }
