"""Scalability study of the paper's Fig. 6: unconstrained stabilizable imitation vs LMI-constrained PGD.

System (Dean et al. 2020, unstable graph Laplacian): ``x_{t+1} = A x_t + B u_t`` with A the n×n
tridiagonal matrix with 1.01 on the diagonal and 0.01 on the first off-diagonals (the paper's n = 3
example, generalised to any n; ρ(A) = 1.01 + 0.02 cos(π/(n+1)) > 1) and B = I.
Demonstrations: the expert is the LQR gain K* (Q = R = I, u = K* x); trajectories start at
x0 ~ N(0, x0_std² I) and are driven by u = K* x + noise·w (exploration, w ~ N(0, I), so that (A, B) is
identifiable by least squares); the imitation labels are the noise-free expert actions K* x.

Common metric: the relative imitation error e(K) = Σ |u*_i − K x_i|² / Σ |u*_i|². A run has
converged at the first iteration with e ≤ tol; its time to convergence is setup time plus the time
of all optimisation iterations up to it (metric evaluation is not timed).

Methods:
- "ours": a stabilizable model (koopman.m2.M2 with φ = identity, [I 0] decoder, linear α, free
  gain K): (A, B, K) learned jointly by Adam on J_SE' + J_SL (docs/method.md Eq. 26); unconstrained,
  A + BK is Schur for every parameter value.
- "pgd": Havens & Hu 2021 projected gradient descent with (Â, B̂) from least squares, on the convex
  reparameterisation K = L Q⁻¹: a gradient step of f(K) = mean |u* − K x|² in (L, Q), then the
  Euclidean projection of (L, Q) onto {Q ⪰ I, [[Q, ÂQ + B̂L], [(ÂQ + B̂L)ᵀ, Q]] ⪰ δ I} — an SDP solved
  with cvxpy every iteration. Any feasible point gives ρ(Â + B̂K) < 1.
Pure maths: no mujoco, mcap, rerun or matplotlib.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from arm_imitation.errors import ConfigError, StabilityError
from arm_imitation.koopman.alpha import AlphaConfig
from arm_imitation.koopman.converse import least_squares_AB, lqr_gain, spectral_radius
from arm_imitation.koopman.m2 import M2, M2Config

METHODS = ("ours", "pgd")
SOLVERS = ("SCS", "CLARABEL")


def laplacian_system(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(A (n, n), B = I (n, n)): tridiagonal A, 1.01 on the diagonal, 0.01 next to it; n >= 2."""
    if n < 2:
        raise ConfigError(f"system dimension n must be >= 2, got {n}")
    off = np.full(n - 1, 0.01)
    return np.diag(np.full(n, 1.01)) + np.diag(off, 1) + np.diag(off, -1), np.eye(n)


@dataclass
class DemoConfig:
    """T: samples per trajectory; samples_per_dim: total samples ≈ samples_per_dim · n (so the
    number of trajectories grows with n, at least min_trajectories); noise: exploration std;
    x0_std: initial-state std; seed."""

    T: int = 50
    samples_per_dim: int = 25
    min_trajectories: int = 4
    noise: float = 0.1
    x0_std: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.T < 2 or self.samples_per_dim < 1 or self.min_trajectories < 1:
            raise ConfigError(
                f"need T >= 2, samples_per_dim >= 1, min_trajectories >= 1; got "
                f"{self.T}, {self.samples_per_dim}, {self.min_trajectories}"
            )
        if not (self.noise > 0 and self.x0_std > 0):
            raise ConfigError(f"need noise > 0 (identifiability) and x0_std > 0; got {self.noise}, {self.x0_std}")


@dataclass(frozen=True)
class Demo:
    """Expert demonstrations: X, U, X_next, U_label each (n_traj, T, n): states, executed inputs,
    successor states and expert labels K* x; A, B, K_expert (n, n)."""

    A: np.ndarray
    B: np.ndarray
    K_expert: np.ndarray
    X: np.ndarray
    U: np.ndarray
    X_next: np.ndarray
    U_label: np.ndarray

    def flat(self, name: str) -> np.ndarray:
        """Field ``name`` as (n_traj · T, n) sample rows."""
        a = getattr(self, name)
        return a.reshape(-1, a.shape[-1])


def make_demo(n: int, cfg: DemoConfig) -> Demo:
    """Seeded expert (LQR) demonstrations on the n-dimensional graph-Laplacian system."""
    A, B = laplacian_system(n)
    K = lqr_gain(A, B).numpy()
    n_traj = max(cfg.min_trajectories, math.ceil(cfg.samples_per_dim * n / cfg.T))
    rng = np.random.default_rng(cfg.seed)
    X, U, Xn = (np.zeros((n_traj, cfg.T, n)) for _ in range(3))
    x = cfg.x0_std * rng.standard_normal((n_traj, n))
    for t in range(cfg.T):
        X[:, t] = x
        U[:, t] = x @ K.T + cfg.noise * rng.standard_normal((n_traj, n))
        x = x @ A.T + U[:, t] @ B.T
        Xn[:, t] = x
    return Demo(A, B, K, X, U, Xn, X @ K.T)


def relative_imitation_error(K: np.ndarray, X: np.ndarray, U_label: np.ndarray) -> float:
    """e(K) = Σ |u*_i − K x_i|² / Σ |u*_i|²: K (m, n), X (M, n), U_label (M, m)."""
    return float(((U_label - X @ K.T) ** 2).sum() / (U_label**2).sum())


@dataclass
class StudyConfig:
    """tol: convergence threshold on e(K); max_iters / max_seconds: per-run limits (a run that hits
    them is "not converged"); ours: Adam lr, init_scale (parameters uniform in [0, init_scale)), loss
    weights c1 (J_SE') and c2 (J_SL); pgd: step_scale (× 1/Lipschitz of f in K), lmi_margin δ,
    solver ("SCS" | "CLARABEL") and solver_eps (None: cvxpy's default)."""

    tol: float = 1e-2
    max_iters: int = 5000
    max_seconds: float = 600.0
    lr: float = 1e-2
    init_scale: float = 0.1
    c1: float = 1.0
    c2: float = 1.0
    step_scale: float = 1.0
    lmi_margin: float = 1e-3
    solver: str = "SCS"
    solver_eps: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ConfigError(f"unknown SDP solver {self.solver!r}; valid: {list(SOLVERS)}")
        if not (self.tol > 0 and self.max_iters >= 1 and self.max_seconds > 0 and self.lr > 0):
            raise ConfigError(
                f"need tol > 0, max_iters >= 1, max_seconds > 0, lr > 0; got "
                f"{self.tol}, {self.max_iters}, {self.max_seconds}, {self.lr}"
            )
        if not (self.init_scale > 0 and self.step_scale > 0 and self.lmi_margin >= 0):
            raise ConfigError(
                f"need init_scale > 0, step_scale > 0, lmi_margin >= 0; got "
                f"{self.init_scale}, {self.step_scale}, {self.lmi_margin}"
            )


@dataclass
class RunResult:
    """One run. seconds: time to convergence (setup + iterations up to the converged one; the total
    spent if not converged); errors[k], times[k]: e(K) and cumulative seconds after k iterations
    (k = 0: after setup); rho_true: ρ(A + B K) of the final K on the true system; extra: method-specific."""

    method: str
    n: int
    converged: bool
    iterations: int
    seconds: float
    setup_seconds: float
    final_error: float
    rho_true: float
    errors: list[float] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    extra: dict = field(default_factory=dict)


def _iterate(method: str, demo: Demo, cfg: StudyConfig, setup: float, step, gain) -> RunResult:
    """Shared loop: timed ``step()``, untimed e(gain()); stops at e <= tol or a limit."""
    X, UL = demo.flat("X"), demo.flat("U_label")
    errors, times, spent = [relative_imitation_error(gain(), X, UL)], [setup], setup
    while errors[-1] > cfg.tol and len(errors) <= cfg.max_iters and spent < cfg.max_seconds:
        t0 = time.perf_counter()
        step()
        spent += time.perf_counter() - t0
        errors.append(relative_imitation_error(gain(), X, UL))
        times.append(spent)
    K = gain()
    rho = spectral_radius(demo.A + demo.B @ K)
    return RunResult(
        method, demo.A.shape[0], errors[-1] <= cfg.tol, len(errors) - 1, spent, setup, errors[-1], rho, errors, times
    )


def run_ours(demo: Demo, cfg: StudyConfig) -> RunResult:
    """Adam on the stabilizable model (M2, φ = identity, linear α, free K); see module docstring."""
    t0 = time.perf_counter()
    n = demo.A.shape[0]
    model = M2(
        M2Config(
            n_models=1,
            n_x=n,
            n_u=n,
            n_z=n,
            decoder="projection",
            gain="K",
            alpha=AlphaConfig(kind="linear", use_u_eq=False),
            c1=cfg.c1,
            c2=cfg.c2,
            c3=0.0,
            reduction="mean",
            init_range=(0.0, cfg.init_scale),
            seed=cfg.seed,
        )
    )
    X, U, UL = (torch.from_numpy(getattr(demo, k))[None] for k in ("X", "U", "U_label"))
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)

    def step() -> None:
        opt.zero_grad(set_to_none=True)
        model.loss(X, U=U, U_label=UL).backward()
        opt.step()

    def gain() -> np.ndarray:
        with torch.no_grad():
            return model.matrices()[2][0].numpy()

    res = _iterate("ours", demo, cfg, time.perf_counter() - t0, step, gain)
    with torch.no_grad():
        res.extra["rho_model_closed_loop"] = float(torch.linalg.eigvals(model.matrices()[3][0]).abs().max())
    return res


def lmi_matrix(A: np.ndarray, B: np.ndarray, L: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """[[Q, AQ + BL], [(AQ + BL)ᵀ, Q]] (2n, 2n); ≻ 0 with Q ≻ 0 ⇔ ρ(A + B L Q⁻¹) < 1 certified."""
    M = A @ Q + B @ L
    return np.block([[Q, M], [M.T, Q]])


class LMIProjector:
    """Euclidean projection of (L̂ (m, n), Q̂ (n, n)) onto {Q ⪰ I, lmi_matrix(A, B, L, Q) ⪰ margin·I}.

    The cvxpy problem is built once (L̂, Q̂ are parameters) and re-solved warm-started per call.
    """

    def __init__(
        self, A: np.ndarray, B: np.ndarray, margin: float = 1e-3, solver: str = "SCS", eps: float | None = None
    ):
        try:
            import cvxpy as cp
        except ImportError as exc:
            raise ConfigError("the PGD baseline needs the paper extra: pip install -e '.[paper]'") from exc

        if solver not in SOLVERS:
            raise ConfigError(f"unknown SDP solver {solver!r}; valid: {list(SOLVERS)}")
        n, m = B.shape
        self.Q, self.L = cp.Variable((n, n), symmetric=True), cp.Variable((m, n))
        self.Q_hat, self.L_hat = cp.Parameter((n, n)), cp.Parameter((m, n))
        M = A @ self.Q + B @ self.L
        cons = [self.Q >> np.eye(n), cp.bmat([[self.Q, M], [M.T, self.Q]]) >> margin * np.eye(2 * n)]
        obj = cp.sum_squares(self.L - self.L_hat) + cp.sum_squares(self.Q - self.Q_hat)
        self.problem = cp.Problem(cp.Minimize(obj), cons)
        self.solver = solver
        self.kwargs = {} if eps is None else ({"eps": eps} if solver == "SCS" else {"tol_gap_rel": eps})

    def __call__(self, L_hat: np.ndarray, Q_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(L, Q) nearest to (L̂, Q̂) in the LMI set. Raises StabilityError if the SDP fails."""
        self.L_hat.value, self.Q_hat.value = L_hat, 0.5 * (Q_hat + Q_hat.T)
        self.problem.solve(solver=self.solver, warm_start=True, **self.kwargs)
        if self.problem.status not in ("optimal", "optimal_inaccurate") or self.L.value is None:
            raise StabilityError(
                f"LMI projection SDP failed with status {self.problem.status!r} (is (A, B) stabilizable?)"
            )
        Q = self.Q.value
        return self.L.value.copy(), 0.5 * (Q + Q.T)


def run_pgd(demo: Demo, cfg: StudyConfig) -> RunResult:
    """Havens & Hu PGD from K = 0 (L = 0, Q = I, projected), (Â, B̂) by least squares; see module docstring."""
    t0 = time.perf_counter()
    X, UL = demo.flat("X"), demo.flat("U_label")
    A_hat, B_hat = (
        t[0].numpy() for t in least_squares_AB(*(torch.from_numpy(demo.flat(k))[None] for k in ("X", "U", "X_next")))
    )
    proj = LMIProjector(A_hat, B_hat, cfg.lmi_margin, cfg.solver, cfg.solver_eps)
    G0, C0 = X.T @ X / len(X), UL.T @ X / len(X)
    eta = cfg.step_scale / (2.0 * np.linalg.eigvalsh(G0)[-1])
    state = dict(zip(("L", "Q"), proj(np.zeros(B_hat.T.shape), np.eye(X.shape[1]))))

    def step() -> None:
        Qi = np.linalg.inv(state["Q"])
        K = state["L"] @ Qi
        G = 2.0 * (K @ G0 - C0)  # ∇_K f
        gQ = -K.T @ G @ Qi
        state["L"], state["Q"] = proj(state["L"] - eta * G @ Qi, state["Q"] - eta * 0.5 * (gQ + gQ.T))

    def gain() -> np.ndarray:
        return state["L"] @ np.linalg.inv(state["Q"])

    res = _iterate("pgd", demo, cfg, time.perf_counter() - t0, step, gain)
    lmi = lmi_matrix(A_hat, B_hat, state["L"], state["Q"])
    res.extra.update(
        lmi_min_eig=float(np.linalg.eigvalsh(lmi)[0]),
        solver=cfg.solver,
        ls_error_A=float(np.abs(A_hat - demo.A).max()),
        ls_error_B=float(np.abs(B_hat - demo.B).max()),
    )
    return res


RUNNERS = {"ours": run_ours, "pgd": run_pgd}


def run_method(method: str, demo: Demo, cfg: StudyConfig) -> RunResult:
    """Run ``method`` ("ours" | "pgd") on ``demo``."""
    if method not in RUNNERS:
        raise ConfigError(f"unknown method {method!r}; valid: {list(METHODS)}")
    return RUNNERS[method](demo, cfg)


def fit_loglog(ns, seconds) -> tuple[float, float]:
    """Least-squares line log10(seconds) = slope · log10(n) + intercept; returns (slope, intercept)."""
    ns, seconds = np.asarray(ns, float), np.asarray(seconds, float)
    if ns.size < 2 or np.unique(ns).size < 2 or not (ns > 0).all() or not (seconds > 0).all():
        raise ConfigError("need >= 2 distinct positive n and positive times to fit a log-log slope")
    slope, intercept = np.polyfit(np.log10(ns), np.log10(seconds), 1)
    return float(slope), float(intercept)
