"""Plant closed-loop terms (joint state): what the arm does under the policy, differentiably.

    J_plant     = mean_i |φ(f(x_i, π(x_i))) − A_CL φ(x_i)|²               (M2; normalised units)
    J_plant_sim = mean_w mean_{t=1..H} |x̂_{w,t} − x̃_{s_w+t}|²,  x̂_{w,0} = x̃_{s_w},
                  x̂_{w,t+1} = f(x̂_{w,t}, π(x̂_{w,t}))                     (any policy kind)

f is one control period of the arm's closed-form rigid-body dynamics
(:meth:`arm_imitation.task.dynamics.RigidArm.step`, semi-implicit Euler) under the policy's torque
π(x) = α(x, K φ(x)) clipped to the actuator limits, so the term is differentiable in every parameter
of φ, α and (A_CL, K). The x_i are a fixed seeded subset of the batch's valid states (the recorded
episodes, and the on-policy and rest episodes once they join), optionally jittered. The paper's
terms ask A_CL to follow the demonstrations and (A, B) to explain recorded transitions; this one
asks that A_CL be what the arm does under the policy, the one-step statement that the plant section
of the certificate checks on the MuJoCo arm (:mod:`arm_imitation.eval.plant_certificate`).

J_plant_sim is the multi-step statement about imitation: from recorded states of the episodes whose
applied torque is the expert's (``sim_win_idx`` of :func:`arm_imitation.learn.batches.masked_batch`),
the arm's closed loop under the policy for H control periods should follow the recorded path. The
paper's terms and J_plant speak of the model; this one speaks of the arm where the demonstrations go.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from arm_imitation.koopman.rollout import apply_matrix
from arm_imitation.task.dynamics import RigidArm


@dataclass(frozen=True)
class PlantStep:
    """One control period of the arm in normalised joint-state units.

    arm: the nominal arm's dynamics; q_goal (2,) rad; x_scale (4,), u_scale (2,) as the Normalizer;
    limits (2,) N·m actuator limits; period s; substeps Euler steps per period.
    """

    arm: RigidArm
    q_goal: np.ndarray
    x_scale: np.ndarray
    u_scale: np.ndarray
    limits: np.ndarray
    period: float
    substeps: int = 5

    @classmethod
    def of(cls, plant, norm, q_goal, substeps: int = 5) -> PlantStep:
        """The step of a :class:`~arm_imitation.sim.plant.Plant` with a Normalizer's scales."""
        q_goal = np.asarray(q_goal, dtype=np.float64)
        limits, period = plant.torque_limits, plant.control_period
        return cls(plant.rigid_arm(), q_goal, norm.x_scale, norm.u_scale, limits, period, substeps)

    def __call__(self, x_n: torch.Tensor, u_n: torch.Tensor) -> torch.Tensor:
        """x⁺_n (..., 4) after one period from x_n (..., 4) under the normalised torque u_n (..., 2)."""
        as_t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64))  # noqa: E731
        xs, us, lim = as_t(self.x_scale), as_t(self.u_scale), as_t(self.limits)
        x = x_n * xs
        tau = torch.maximum(torch.minimum(u_n * us, lim), -lim)
        q, qd = self.arm.step(x[..., :2] + as_t(self.q_goal), x[..., 2:], tau, self.period, self.substeps, torch)
        return torch.cat([q - as_t(self.q_goal), qd], -1) / xs


def tube_states(batch: dict, n: int, seed: int, jitter: float = 0.0) -> torch.Tensor:
    """A seeded subset of at most ``n`` valid states of a masked batch (E, 1, T, n_x) -> (E, n', n_x),
    each moved by Gaussian noise of standard deviation ``jitter`` (normalised units; 0: as recorded)."""
    mask = batch["mask"][0, 0].numpy()
    valid = np.flatnonzero(mask)
    rng = np.random.default_rng([seed, 53])
    pick = np.sort(rng.choice(valid, size=min(n, valid.size), replace=False))
    X = batch["X"][:, 0, torch.from_numpy(pick)]
    if jitter > 0:
        X = X + jitter * torch.from_numpy(rng.standard_normal(tuple(X.shape[1:])))
    return X


def plant_loss(model, step: PlantStep, X: torch.Tensor) -> torch.Tensor:
    """(E,) J_plant of the module docstring at the states X (E, P, 4)."""
    _, _, K, A_cl = model.matrices()
    Z = model.encode(X)  # φ(x) once, for the policy u = α(x, K φ(x)) and for A_CL φ(x)
    X_next = step(X, model.alpha(X, apply_matrix(K, Z)))
    err = model.encode(X_next) - apply_matrix(A_cl, Z)
    return (err**2).sum(-1).mean(-1)


def plant_sim_loss(torque, step: PlantStep, X: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(E,) J_plant_sim of the module docstring: ``torque`` maps x_n (E, W, 4) to u_n (E, W, 2);
    X (E, T, 4) the batch's normalised states; idx (W, H+1) window sample indices (0 without windows)."""
    H = idx.shape[1] - 1
    if idx.shape[0] == 0 or H < 1:
        return torch.zeros(X.shape[0], dtype=X.dtype)
    x = X[:, idx[:, 0]]
    total = torch.zeros(X.shape[0], dtype=X.dtype)
    for j in range(1, H + 1):
        x = step(x, torque(x))
        total = total + ((x - X[:, idx[:, j]]) ** 2).sum(-1).mean(-1)
    return total / H
