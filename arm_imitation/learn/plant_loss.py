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

J_plant_lyap is the multi-step statement about the certificate, on the same windows (M2):

    J_plant_lyap = mean_w mean_{t<H} τ·softplus(((V(x̂_{w,t+1}) − V(x̂_{w,t})) / V(x̂_{w,t})) / τ),

V(x) = φ(x)ᵀPφ(x) with P − A_CLᵀPA_CL = Q, Q the model's current Lyapunov weight (the identity
while training), so it asks V to fall along the arm's closed loop, not only along the model's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from arm_imitation.koopman.lyapunov_weight import doubling_passes, lyapunov_sum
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


def arm_windows(torque, step: PlantStep, X: torch.Tensor, idx: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
    """The arm's closed loop x̂_{w,t}, t = 0..H, from the windows' first states, and its J_plant_sim:
    ``torque`` maps x_n (E, W, 4) to u_n (E, W, 2); X (E, T, 4) the batch's normalised states; idx
    (W, H+1) window sample indices -> (H + 1 tensors (E, W, 4), J_plant_sim (E,)); without windows
    (W = 0 or H < 1), no states and J_plant_sim = 0."""
    H = idx.shape[1] - 1
    if idx.shape[0] == 0 or H < 1:
        return [], torch.zeros(X.shape[0], dtype=X.dtype)
    x = X[:, idx[:, 0]]
    traj, total = [x], torch.zeros(X.shape[0], dtype=X.dtype)
    for j in range(1, H + 1):
        x = step(x, torque(x))
        traj.append(x)
        total = total + ((x - X[:, idx[:, j]]) ** 2).sum(-1).mean(-1)
    return traj, total / H


V_FLOOR = 1e-12
"""Floor of V(x̂_{w,t}) in J_plant_lyap's denominator, so a window at the goal itself (V = 0) stays finite."""


def lyapunov_rise(model, traj: list[torch.Tensor], tau: float) -> torch.Tensor:
    """(E,) J_plant_lyap of the module docstring along ``traj`` (:func:`arm_windows`: H + 1 ≥ 2 states
    (E, W, 4)) for an M2 ``model``; differentiable in φ, A_CL (through P) and the states."""
    A_cl, Q = model.matrices()[3], model.lyapunov_weight()
    passes = max(doubling_passes(a.detach().numpy()) for a in A_cl)
    P = torch.stack([lyapunov_sum(A_cl[e], Q[e], passes) for e in range(A_cl.shape[0])])
    V = [torch.einsum("ewi,eij,ewj->ew", z, P, z) for z in map(model.encode, traj)]
    rise = [tau * torch.nn.functional.softplus((v1 - v0) / (tau * v0.clamp_min(V_FLOOR))) for v0, v1 in zip(V, V[1:])]
    return torch.stack(rise, -1).mean((-2, -1))


def plant_sim_loss(torque, step: PlantStep, X: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(E,) J_plant_sim of the module docstring: ``torque`` maps x_n (E, W, 4) to u_n (E, W, 2);
    X (E, T, 4) the batch's normalised states; idx (W, H+1) window sample indices (0 without windows)."""
    return arm_windows(torque, step, X, idx)[1]


@dataclass(frozen=True)
class SimTerms:
    """J_plant_sim and J_plant_lyap on one rollout of the windows idx (W, H+1) of X (E, T, 4), each
    with its weight (a term of weight 0 is not computed); ``model`` (an M2) is needed for J_plant_lyap.
    With 0 < ``max_windows`` < W every call rolls out a fresh draw of that many windows (torch's
    global generator, so a seeded run stays deterministic): a stochastic estimate of both terms
    whose cost no longer grows with the data."""

    step: PlantStep
    X: torch.Tensor
    idx: torch.Tensor
    c_sim: float
    c_lyap: float = 0.0
    tau: float = 0.005
    model: object = None
    max_windows: int = 0

    def __call__(self, torque) -> dict[str, tuple[float, torch.Tensor]]:
        """{"plant_sim" / "plant_lyap": (weight, value (E,))} of the terms with a weight > 0."""
        idx, W = self.idx, self.idx.shape[0]
        if 0 < self.max_windows < W:
            idx = idx[torch.randperm(W)[: self.max_windows]]
        traj, sim = arm_windows(torque, self.step, self.X, idx)
        out = {}
        if self.c_sim > 0:
            out["plant_sim"] = (self.c_sim, sim)
        if self.c_lyap > 0:
            lyap = lyapunov_rise(self.model, traj, self.tau) if traj else torch.zeros_like(sim)
            out["plant_lyap"] = (self.c_lyap, lyap)
        return out
