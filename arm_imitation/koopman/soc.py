"""SOC baseline (Mamakoukas et al. 2020): stable linear model A = S⁻¹ O C S on a fixed lifting.

S invertible, O orthogonal, C = Cᵀ with eigenvalues in [0, c_max] (c_max ≤ 1), so A is similar to
O C and ρ(A) ≤ ‖O C‖₂ = ‖C‖₂ ≤ c_max ≤ 1 (stable in SOC's sense: ρ ≤ 1, not strictly < 1).

Lifting (fixed, not learned — the choice documented for Fig. 4): "poly" (default, z = [x ; all
monomials of x of degree 2..degree], degree 2: N = 14 for the LASA state [pos; vel]) or "state"
(z = x, N = n_x: a stable linear model of the state itself); both have φ(0) = 0 and the exact left
inverse [I 0]. On the LASA protocol "poly" (degree 2) gave no NSE > 1 outlier, as the paper reports
for SOC, and "state" gave 6 of 182.

Fit: min ‖(Y − A X) W^{1/2}‖²_F over the lifted one-step pairs, W = per-trajectory weights
1 / (number of pairs) (the paper's ‖Y − AX‖²_F up to a constant when all trajectories have the same
length; equals loss_terms()["pred"]). Projected fast gradient (Nesterov) on (S, O, C) with autograd
gradients, per-model backtracking (a step that does not decrease the objective is rejected, the step
halved and the momentum restarted) and the projections: O ← polar factor U Vᵀ (nearest orthogonal),
C ← eigenvalues clipped to [0, c_max], S ← singular values divided by the largest and clipped to
≥ s_min (A is invariant to scaling S). Initialisation: S = I and (O, C) from the polar
decomposition of the least-squares A. Batched over E models (leading dimension), float64.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn

from arm_imitation.errors import ConfigError, DataShapeError

from .base import Autonomous
from .converse import least_squares_A
from .lkis import weighted_pairs
from .nets import select_models
from .rollout import apply_matrix, check_trajectories

LIFTINGS = ("state", "poly")


@dataclass
class SOCConfig:
    """n_models: E; n_x: state dimension; lifting: "poly" (with ``degree`` >= 2) | "state";
    c_max: eigenvalue bound of C (0 < c_max <= 1); s_min: floor of σ_min(S)/σ_max(S);
    iters: most fast-gradient iterations; tol, patience: stop when every model's objective fell by
    less than tol (relative) over the last ``patience`` iterations; ridge: of the initial least squares."""

    n_models: int
    n_x: int
    lifting: str = "poly"
    degree: int = 2
    c_max: float = 1.0
    s_min: float = 1e-6
    iters: int = 2000
    tol: float = 1e-9
    patience: int = 20
    ridge: float = 1e-9

    def __post_init__(self) -> None:
        if self.n_models < 1 or self.n_x < 1:
            raise ConfigError(f"n_models and n_x must be >= 1, got {self.n_models}, {self.n_x}")
        if self.lifting not in LIFTINGS:
            raise ConfigError(f"unknown lifting {self.lifting!r}; valid: {list(LIFTINGS)}")
        if self.lifting == "poly" and self.degree < 2:
            raise ConfigError(f"poly lifting needs degree >= 2, got {self.degree}")
        if not (0 < self.c_max <= 1 and 0 < self.s_min < 1):
            raise ConfigError(f"need 0 < c_max <= 1 and 0 < s_min < 1, got {self.c_max}, {self.s_min}")
        if not (self.iters >= 1 and self.tol >= 0 and self.patience >= 1 and self.ridge >= 0):
            raise ConfigError(
                f"need iters >= 1, tol >= 0, patience >= 1, ridge >= 0; got "
                f"{self.iters}, {self.tol}, {self.patience}, {self.ridge}"
            )

    def monomials(self) -> list[tuple[int, ...]]:
        """Index tuples of the poly lifting's monomials of degree 2..degree ([] for "state")."""
        if self.lifting == "state":
            return []
        return [
            c for k in range(2, self.degree + 1) for c in itertools.combinations_with_replacement(range(self.n_x), k)
        ]

    @property
    def n_z(self) -> int:
        """Lifted dimension N."""
        return self.n_x + len(self.monomials())


def project_orthogonal(O: torch.Tensor) -> torch.Tensor:
    """Nearest orthogonal matrix (polar factor U Vᵀ of O = U Σ Vᵀ): (..., N, N)."""
    U, _, Vh = torch.linalg.svd(O)
    return U @ Vh


def project_psd(C: torch.Tensor, c_max: float = 1.0) -> torch.Tensor:
    """Symmetric part of C with eigenvalues clipped to [0, c_max]: (..., N, N)."""
    w, V = torch.linalg.eigh(0.5 * (C + C.transpose(-1, -2)))
    return (V * w.clamp(0.0, c_max).unsqueeze(-2)) @ V.transpose(-1, -2)


def project_invertible(S: torch.Tensor, s_min: float = 1e-6) -> torch.Tensor:
    """S rescaled to σ_max = 1 with singular values clipped to >= s_min: (..., N, N)."""
    U, s, Vh = torch.linalg.svd(S)
    s = (s / s[..., :1].clamp(min=torch.finfo(S.dtype).tiny)).clamp(min=s_min)
    return (U * s.unsqueeze(-2)) @ Vh


def soc_matrix(S: torch.Tensor, O: torch.Tensor, C: torch.Tensor) -> torch.Tensor:
    """A = S⁻¹ O C S: (..., N, N)."""
    return torch.linalg.solve(S, O @ C @ S)


def _where(ok: torch.Tensor, a: tuple, b: tuple) -> tuple:
    return tuple(torch.where(ok[:, None, None], x, y) for x, y in zip(a, b))


class SOC(Autonomous, nn.Module):
    """Batch of E SOC models: buffers S, O, C (E, N, N); A() = S⁻¹ O C S (ρ ≤ c_max ≤ 1)."""

    name = "soc"

    def __init__(self, config: SOCConfig):
        super().__init__()
        self.config = config
        self.n_models = config.n_models
        E, N = config.n_models, config.n_z
        eye = torch.eye(N, dtype=torch.float64).expand(E, N, N)
        self.register_buffer("S", eye.clone())
        self.register_buffer("O", eye.clone())
        self.register_buffer("C", torch.zeros(E, N, N, dtype=torch.float64))

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Fixed lifting: (E, ..., n_x) -> (E, ..., N); φ(0) = 0."""
        if self.config.lifting == "state":
            return x
        feats = [x] + [x[..., list(m)].prod(-1, keepdim=True) for m in self.config.monomials()]
        return torch.cat(feats, dim=-1)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Exact left inverse [I 0]: (E, ..., N) -> (E, ..., n_x)."""
        return z[..., : self.config.n_x]

    def A(self) -> torch.Tensor:
        """(E, N, N) state matrix S⁻¹ O C S."""
        return soc_matrix(self.S, self.O, self.C)

    def loss_terms(
        self, X: torch.Tensor, mask: torch.Tensor | None = None, *, U=None, U_label=None
    ) -> dict[str, torch.Tensor]:
        """{"pred": Σ_b mean_t |z_{t+1} − A z_t|², "total": same}, each (E,). X (E, B, T, n_x)."""
        if U is not None or U_label is not None:
            raise DataShapeError("SOC is autonomous: loss() takes no inputs U / U_label")
        X, mask = check_trajectories(X, mask, self.n_models, self.config.n_x)
        Z0, Z1 = weighted_pairs(self.encode(X), mask)
        pred = ((Z1 - apply_matrix(self.A(), Z0)) ** 2).sum((-1, -2))
        return {"pred": pred, "total": pred}

    def loss(self, X: torch.Tensor, mask: torch.Tensor | None = None, *, U=None, U_label=None) -> torch.Tensor:
        """Scalar loss summed over models (see loss_terms)."""
        return self.loss_terms(X, mask, U=U, U_label=U_label)["total"].sum()

    def project(self, S: torch.Tensor, O: torch.Tensor, C: torch.Tensor) -> tuple:
        """(S, O, C) projected onto the feasible set (module docstring)."""
        return project_invertible(S, self.config.s_min), project_orthogonal(O), project_psd(C, self.config.c_max)

    @torch.no_grad()
    def fit(self, X: torch.Tensor, mask: torch.Tensor | None = None) -> list[float]:
        """Fit every model to its trajectories X (E, B, T, n_x); returns the mean objective per iteration."""
        X, mask = check_trajectories(X, mask, self.n_models, self.config.n_x)
        Z0, Z1 = weighted_pairs(self.encode(X), mask)
        G, H, c = Z0.transpose(-1, -2) @ Z0, Z1.transpose(-1, -2) @ Z0, (Z1**2).sum((-1, -2))

        def objective(p: tuple) -> torch.Tensor:  # Σ|z1 − A z0|² = c − 2⟨A, H⟩ + ⟨A G, A⟩, (E,)
            A = soc_matrix(*p)
            return c - 2.0 * (A * H).sum((-1, -2)) + ((A @ G) * A).sum((-1, -2))

        U, s, Vh = torch.linalg.svd(least_squares_A(Z0, Z1, self.config.ridge))  # polar: A = (U Vh)(Vh^T s Vh)
        x = self.project(
            torch.eye(G.shape[-1], dtype=G.dtype).expand_as(G).clone(),
            U @ Vh,
            (Vh.transpose(-1, -2) * s.unsqueeze(-2)) @ Vh,
        )
        fx = objective(x)
        y, t = x, torch.ones_like(fx)
        step = 1.0 / torch.linalg.eigvalsh(G)[..., -1].clamp(min=1e-300)
        history = [float(fx.mean())]
        hist_fx = [fx]
        for _ in range(self.config.iters):
            with torch.enable_grad():
                leaves = tuple(p.detach().requires_grad_() for p in y)
                grads = torch.autograd.grad(objective(leaves).sum(), leaves)
            cand = self.project(*(p - step[:, None, None] * g for p, g in zip(y, grads)))
            fc = objective(cand)
            ok = torch.isfinite(fc) & (fc <= fx)
            t_new = 0.5 * (1.0 + torch.sqrt(1.0 + 4.0 * t * t))
            beta = ((t - 1.0) / t_new)[:, None, None]
            y = _where(ok, self.project(*(a + beta * (a - b) for a, b in zip(cand, x))), x)
            x = _where(ok, cand, x)
            fx = torch.where(ok, fc, fx)
            t = torch.where(ok, t_new, torch.ones_like(t))
            step = torch.where(ok, step * 1.05, step * 0.5)
            history.append(float(fx.mean()))
            hist_fx.append(fx)
            if self._stalled(hist_fx):
                break
        self.S.copy_(x[0]), self.O.copy_(x[1]), self.C.copy_(x[2])
        return history

    def _stalled(self, hist: list[torch.Tensor]) -> bool:
        k = self.config.patience
        if len(hist) <= k:
            return False
        old, new = hist[-1 - k], hist[-1]
        return bool(((old - new) <= self.config.tol * old.abs().clamp(min=1e-300)).all())

    def subset(self, indices: Sequence[int]) -> SOC:
        """New SOC holding copies of models ``indices``."""
        if not indices or not all(0 <= int(i) < self.n_models for i in indices):
            raise DataShapeError(f"indices must be non-empty and in [0, {self.n_models}), got {list(indices)}")
        import dataclasses

        new = select_models(self, indices)
        new.config = dataclasses.replace(self.config, n_models=len(indices))
        return new

    def certificate(self) -> dict:
        """Spectral radius per model (≤ c_max by construction), Lyapunov certificate where ρ < 1."""
        from .certificate import certificate

        return certificate(self)
