"""Feedback-gain labels: the expert's local feedback law as a training target (joint-space state).

A torque label fixes the policy's u at a visited state, not its slope; the slope transverse to the
demonstrated path is only weakly implied by the torque-noise episodes, and the learned position
gains ∂u/∂q come out several times weaker than the computed-torque expert's (≈ −M(q)·kp).
:func:`gain_targets` computes, at a seeded subsample of labelled recorded samples, the expert's
Jacobian J_e = ∂τ_expert(k, x)/∂x (central differences of the time-indexed law at the sample's own
step and reference, mj_inverse inside) in normalised units, and the projector P⊥ that removes the
reference's direction of motion in state space there (the along-path slope of a time-indexed expert,
"catch up with the reference", is not a state-feedback property; at rest P⊥ = I).
:func:`gain_loss` is mean |(J_π − J_e) P⊥|²_F with J_π the policy's Jacobian by central differences
through the model (differentiable in its parameters).
"""

from __future__ import annotations

import numpy as np
import torch

from arm_imitation.learn.batches import episode_kind

GAIN_KINDS = ("clean", "noise", "perturb", "goal")


def expert_jacobian(labeller, k: int, q: np.ndarray, qd: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """∂τ/∂[q, q̇] (2, 4), N·m per rad and per rad/s, of the unclipped expert law at step k."""
    J = np.zeros((2, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        J[:, j] = (labeller.command(k, q + e[:2], qd + e[2:]) - labeller.command(k, q - e[:2], qd - e[2:])) / (2 * h)
    return J


def _at_rest(labeller, kind: str, t: int) -> bool:
    if kind == "goal":
        return True
    ref = labeller.ref
    k = min(t, len(ref) - 2)
    return float(np.abs(ref.qd[k]).max() + np.abs(ref.qd[k + 1]).max()) < 1e-9


def _projector(ref, t: int, x_scale: np.ndarray, tol: float) -> np.ndarray:
    """I minus the outer product of the reference's normalised direction of motion at sample t."""
    k0, k1 = max(t - 1, 0), min(t + 1, len(ref) - 1)
    tan = np.concatenate([ref.q[k1] - ref.q[k0], ref.qd[k1] - ref.qd[k0]]) / x_scale
    P = np.eye(4)
    if np.linalg.norm(tan) > tol:
        d = tan / np.linalg.norm(tan)
        P -= np.outer(d, d)
    return P


def gain_targets(episodes: list[dict], labellers: dict, norm, q_goal, n_samples: int, seed: int, where: str = "all"):
    """{"X" (P, 4) normalised states, "J" (P, 2, 4) normalised expert Jacobians, "P" (P, 4, 4)
    projectors} from joint-space episodes; ``labellers``: demo -> {"path": ExpertLabeller, "goal":
    ExpertLabeller}; ``where``: "all" labelled recorded samples, or "rest" only those whose
    reference is at rest (goal episodes and the settle phase: there the expert is a state feedback)."""
    lab = lambda e: labellers[e["demo"]]["goal" if episode_kind(e) == "goal" else "path"]  # noqa: E731
    rows = [
        (i, t)
        for i, e in enumerate(episodes)
        if episode_kind(e) in GAIN_KINDS
        for t in range(len(e["x"]))
        if where == "all" or _at_rest(lab(e), episode_kind(e), t)
    ]
    pick = np.random.default_rng([seed, 31]).choice(len(rows), size=min(n_samples, len(rows)), replace=False)
    xs, us = np.asarray(norm.x_scale), np.asarray(norm.u_scale)
    X, J, P = [], [], []
    for i, t in (rows[r] for r in sorted(pick)):
        e, x = episodes[i], episodes[i]["x"][t]
        J.append(expert_jacobian(lab(e), t, x[:2] + np.asarray(q_goal), x[2:]) * xs[None, :] / us[:, None])
        P.append(_projector(lab(e).ref, t, xs, 1e-3))
        X.append(x / xs)
    return {"X": np.asarray(X), "J": np.asarray(J), "P": np.asarray(P)}


def policy_jacobian(policy_fn, X: torch.Tensor, h: float = 1e-4) -> torch.Tensor:
    """J (E, P, m, n) of policy_fn: (E, P', n) -> (E, P', m) at X (E, P, n), by central differences."""
    E, P, n = X.shape
    eye = torch.eye(n, dtype=X.dtype) * h
    pts = torch.cat([X[:, :, None, :] + eye, X[:, :, None, :] - eye], dim=2).reshape(E, P * 2 * n, n)
    U = policy_fn(pts).reshape(E, P, 2, n, -1)
    return ((U[:, :, 0] - U[:, :, 1]) / (2 * h)).transpose(-1, -2)


def gain_loss(policy_fn, targets: dict[str, torch.Tensor]) -> torch.Tensor:
    """(E,) mean over the samples of |(J_π − J_e) P⊥|²_F."""
    D = (policy_jacobian(policy_fn, targets["X"]) - targets["J"]) @ targets["P"]
    return (D**2).sum(dim=(-1, -2)).mean(-1)
