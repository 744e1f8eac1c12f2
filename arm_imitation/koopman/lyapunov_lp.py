"""The certificate's weight Q chosen by a convex program so that V is monotone along whole rollouts.

:func:`arm_imitation.koopman.lyapunov_weight.fit_weight` asks V = zᵀPz to fall over single steps,
relative to V at each step, by a smooth non-convex search. What the evaluation judges is different:
along a rollout z_0, …, z_T, V is *monotone* when every rise V(z_{t+1}) − V(z_t) is at most
``rtol · V(z_0)``. In P this is a set of linear inequalities, and the model's certificate
P − A_CLᵀPA_CL = Q ≻ 0 is a linear matrix inequality, so the search is convex:

    minimise   (1/R) Σ_r s_r + (w/M) Σ_i σ_i     subject to
      ⟨P, z_{r,t+1}z_{r,t+1}ᵀ − z_{r,t}z_{r,t}ᵀ − m z_{r,0}z_{r,0}ᵀ⟩ ≤ s_r V_ref(z_{r,0})  (judged steps t of r)
      ⟨P, y_i y_iᵀ − (1 − δ) x_i x_iᵀ⟩ ≤ σ_i V_ref(x_i)                                 (single steps x_i → y_i)
      Q = P − A_CLᵀPA_CL ⪰ (ε/N) I,  tr Q = 1,  s, σ ≥ 0,

with margin m on the rollouts, a required decrease δ on the single steps, weight w and V_ref the
quadratic form of a reference P_ref (the slacks are in units of V_ref). s_r is the largest violation
along rollout r (zero when V is monotone along it with margin m), so the sum is a convex surrogate of
the number of rollouts along which V is not monotone. It is solved by Clarabel through cvxpy (SCS
where Clarabel stops on a numerical error), in coordinates where P_ref is the identity, with the
rollout rows added by cutting planes: first the ``rows_per_round`` rows of each rollout that V_ref
violates most, then each round the rows the last solution violates most, until none is left.
A rollout no certificate can make monotone pulls P towards it at the expense of the others; with
``passes`` > 1 the program is solved again, each time with rollout r weighing c / (s_r + c) by its
violation s_r in the pass before (c = ``give_up``; the reweighted-ℓ1 surrogate of the count of
violated rollouts), so that a rollout far from monotone soon weighs little. One pass is the
default: on the validation runs further passes made V monotone along hardly more rollouts
(docs/method.md) at twice the cost.
Pure maths: no simulator here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arm_imitation.errors import ConfigError, DataShapeError, StabilityError

from .converse import require_schur


@dataclass(frozen=True)
class LPFitConfig:
    """margin m (relative to V(z_0)) of the rollouts; decrease δ and weight w of the single steps;
    eps: λmin(Q) ≥ eps / N with tr Q = 1; rows_per_round and rounds of the cutting planes; passes
    of the program (1: no reweighting; each further pass reweighs with scale give_up, module docstring)."""

    margin: float = 5e-4
    step_decrease: float = 0.01
    step_weight: float = 1.0
    eps: float = 1e-4
    rows_per_round: int = 5
    rounds: int = 10
    give_up: float = 0.02
    passes: int = 1

    def __post_init__(self) -> None:
        ok = (
            0 <= self.margin < 1
            and 0 <= self.step_decrease < 1
            and self.step_weight >= 0
            and 0 < self.eps <= 1
            and self.rows_per_round >= 1
            and self.rounds >= 1
            and self.give_up > 0
            and self.passes >= 1
        )
        if not ok:
            raise ConfigError(
                "need margin and step_decrease in [0, 1), step_weight >= 0, eps in (0, 1], rows_per_round >= 1, "
                f"rounds >= 1, give_up > 0, passes >= 1; got {self}"
            )


def _svec_rows(after: np.ndarray, before: np.ndarray) -> np.ndarray:
    """Rows r (n, N(N+1)/2) with r · svec(X) = aᵀXa − bᵀXb for symmetric X (upper triangle, row-major)."""
    N = after.shape[1]
    iu = np.triu_indices(N)
    weight = np.where(iu[0] == iu[1], 1.0, 2.0)
    return (after[:, iu[0]] * after[:, iu[1]] - before[:, iu[0]] * before[:, iu[1]]) * weight


def _rollout_rows(z: np.ndarray, keep: np.ndarray, W: np.ndarray, margin: float) -> np.ndarray:
    """The rollout's judged-step rows in whitened coordinates, in units of V_ref(z_0)."""
    zw = z @ W.T
    start = np.broadcast_to(np.sqrt(margin) * zw[0], zw[1:].shape)
    rows = _svec_rows(zw[1:], zw[:-1]) - _svec_rows(start, np.zeros_like(start))
    return rows[keep] / max(float(zw[0] @ zw[0]), 1e-300)


def _check(A: np.ndarray, rollouts, steps) -> None:
    N = A.shape[0]
    for z, keep in rollouts:
        if z.ndim != 2 or z.shape[1] != N or keep.shape != (len(z) - 1,):
            raise DataShapeError(f"a rollout needs z (T, {N}) and keep (T - 1,), got {z.shape} and {keep.shape}")
    for z0, z1 in steps:
        if z0.shape != z1.shape or z0.ndim != 2 or z0.shape[1] != N:
            raise DataShapeError(f"single steps need z0 and z1 both (n, {N}), got {z0.shape} and {z1.shape}")


def fit_weight_lp(A: np.ndarray, rollouts, steps=(), P_ref: np.ndarray | None = None, cfg: LPFitConfig = LPFitConfig()):
    """Q (N, N) (symmetric, trace 1, λmin ≥ eps/N) of the convex program of the module docstring.

    A (N, N) Schur (else StabilityError); rollouts: (z (T, N), keep (T − 1,) bool: the steps judged)
    per rollout; steps: sets (z0, z1) (n, N) of single steps; P_ref (N, N) ≻ 0: the reference
    (default: P of Q = I / N). Rows that are not finite are left out."""
    import cvxpy as cp

    N = A.shape[0]
    require_schur(A, "the closed loop A whose certificate is weighed")
    _check(A, rollouts, steps)
    if P_ref is None:
        from .converse import lyapunov_P

        P_ref = lyapunov_P(A, np.eye(N) / N)
    lam, U = np.linalg.eigh(0.5 * (P_ref + P_ref.T))
    if not lam[0] > 0:
        raise StabilityError(f"the reference P must be positive definite (λmin = {lam[0]:.3g})")
    W = (U * np.sqrt(lam)).T  # P_ref = WᵀW; X = W⁻ᵀPW⁻¹ is the variable
    W_inv = np.linalg.inv(W)
    blocks = [_rollout_rows(z, keep, W, cfg.margin) for z, keep in rollouts if np.all(np.isfinite(z))]
    blocks = [b for b in blocks if len(b)]
    X = cp.Variable((N, N), symmetric=True)
    x = cp.hstack([X[i, j] for i, j in zip(*np.triu_indices(N))])
    A_w = W @ A @ W_inv
    Q = W.T @ (X - A_w.T @ X @ A_w) @ W
    s = cp.Variable(len(blocks), nonneg=True)
    cons = [cp.trace(Q) == 1, Q >> (cfg.eps / N) * np.eye(N)]
    steps_term = _step_terms(steps, W, x, cfg, cons)
    x_val = _cutting_planes(blocks, cp.Problem, cons, (X, x, s), steps_term, cfg)
    P = W.T @ _unvec(x_val, N) @ W
    return _weight_of(P, A, cfg.eps)


def _cutting_planes(blocks, problem, cons, variables, steps_term, cfg: LPFitConfig) -> np.ndarray:
    """svec(X) at the optimum, rollout rows added round by round; each pass after the first weighs
    rollout r by give_up / (s_r + give_up) with s_r from the pass before."""
    import cvxpy as cp

    X, x, s = variables
    N = X.shape[0]
    x_val, s_val = np.eye(N)[np.triu_indices(N)], np.zeros(len(blocks))
    active = [np.zeros(len(b), bool) for b in blocks]
    _add_rows(blocks, active, x_val, s_val, cfg.rows_per_round)
    weight = np.ones(len(blocks))
    for _ in range(cfg.passes):
        for _ in range(cfg.rounds):
            picked = [(b[a], np.full(int(a.sum()), r)) for r, (b, a) in enumerate(zip(blocks, active)) if a.any()]
            extra = []
            if picked:
                rows, owner = np.concatenate([m for m, _ in picked]), np.concatenate([i for _, i in picked])
                extra = [rows @ x <= s[owner]]
            _solve(problem(cp.Minimize(weight @ s / max(len(blocks), 1) + steps_term), cons + extra))
            if X.value is None:
                raise StabilityError("the convex program for the Lyapunov weight found no solution")
            x_val, s_val = X.value[np.triu_indices(N)], np.asarray(s.value if blocks else [], dtype=np.float64)
            if not _add_rows(blocks, active, x_val, s_val, cfg.rows_per_round):
                break
        weight = cfg.give_up / (s_val + cfg.give_up)
    return x_val


def _unvec(x_val: np.ndarray, N: int) -> np.ndarray:
    """The symmetric (N, N) matrix of its upper triangle ``x_val`` (row-major)."""
    X = np.zeros((N, N))
    X[np.triu_indices(N)] = x_val
    return X + np.triu(X, 1).T


def _solve(problem) -> None:
    """Clarabel on one thread (a second one slows this problem down), or SCS where Clarabel stops on
    a numerical error (as it can at a zero optimum). A solution reported inaccurate is used as it is,
    without cvxpy's warning: the Q it gives is a certificate of the model whatever its accuracy
    (:func:`_weight_of`), and the caller judges it."""
    import warnings

    import cvxpy as cp

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")
        try:
            problem.solve(solver=cp.CLARABEL, max_threads=1)
        except cp.error.SolverError:
            problem.solve(solver=cp.SCS, eps_abs=1e-9, eps_rel=1e-9, max_iters=20000)


def _step_terms(steps, W: np.ndarray, x, cfg: LPFitConfig, cons: list):
    """The single steps' slack rows (appended to ``cons``) and their share of the objective."""
    import cvxpy as cp

    pairs = [(z0, z1) for z0, z1 in steps]
    if cfg.step_weight == 0 or not pairs:
        return 0
    z0 = np.concatenate([a for a, _ in pairs]) @ W.T
    z1 = np.concatenate([b for _, b in pairs]) @ W.T
    ok = np.all(np.isfinite(z0), axis=1) & np.all(np.isfinite(z1), axis=1)
    z0, z1 = z0[ok], z1[ok]
    rows = _svec_rows(z1, np.sqrt(1.0 - cfg.step_decrease) * z0) / np.maximum((z0**2).sum(1), 1e-300)[:, None]
    sigma = cp.Variable(len(rows), nonneg=True)
    cons.append(rows @ x <= sigma)
    return cfg.step_weight * cp.sum(sigma) / max(len(rows), 1)


def _add_rows(blocks, active, x_val, s_val, per_round: int) -> bool:
    """Mark, per rollout, up to ``per_round`` inactive rows the solution (x_val, s_val) violates most
    (before any row is active, simply the largest); False when no row is violated beyond its slack."""
    first = not any(a.any() for a in active)
    added = False
    for r, (b, a) in enumerate(zip(blocks, active)):
        viol = b @ x_val - (0.0 if first else s_val[r] + 1e-9)
        order = [k for k in np.argsort(-viol) if not a[k] and (first or viol[k] > 0)][:per_round]
        a[order] = True
        added |= bool(order)
    return added


def _weight_of(P: np.ndarray, A: np.ndarray, eps: float) -> np.ndarray:
    """Q = P − AᵀPA, symmetric, with eigenvalues floored at eps / N (the solver's tolerance) and trace 1."""
    N = A.shape[0]
    Q = P - A.T @ P @ A
    lam, U = np.linalg.eigh(0.5 * (Q + Q.T))
    lam = np.maximum(lam, eps / N)
    Q = (U * (lam / lam.sum())) @ U.T
    return 0.5 * (Q + Q.T)
