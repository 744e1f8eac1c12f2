"""M2: batched stabilizable Koopman model z = φ(x), z_{t+1} = A z_t + B v_t, x = φ_L(z), u = α(x, v).

(A, B, K, A_CL) come from ``stabilizable_triple`` (A + BK = A_CL, ρ(A_CL) < 1 for every parameter
value); the deployed policy is u = α(x, K φ(x)). Loss (docs/method.md Eq. 26, plus an optional torque-space
imitation term): c1 J_SE' + c2 J_SL + c3 α_rec J_RE' + c4 J_U, where with z̃ = φ(x̃),
ṽ = α⁻¹(x̃, ũ_exec), ṽᴸ = α⁻¹(x̃, ũ_label):
  J_SE' = Σ |z̃_{t+1} − A z̃_t − B ṽ_t|²,  J_SL = Σ |z̃_{t+1} − A_CL z̃_t|² + Σ |ṽᴸ_t − K z̃_t|²,
  J_RE' = Σ |x̃_t − φ_L(z̃_t)|²,           J_U  = Σ |ũ_label,t − α(x̃_t, K z̃_t)|².
Transition sums run over pairs (t, t+1) both valid; the others over valid samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from arm_imitation.errors import ConfigError, DataShapeError

from .alpha import Alpha, AlphaConfig
from .base import REDUCTIONS, LiftedModel, normalise_fields, reduce_masked, seeds_of, validate_common
from .converse import converse_stabilizable
from .nets import batched_uniform, make_generators
from .rollout import apply_matrix, check_trajectories, power_rollout
from .stabilizable import stabilizable_triple

GAINS = ("S", "K")
LYAPUNOV_WEIGHTS = ("identity", "fitted")


@dataclass
class M2Config:
    """Configuration of a batch of M2 models (fields as in M1Config, plus):

    n_u: input dimension m (<= n_z); gain: free parameter "S" (paper) or "K"; alpha: AlphaConfig;
    c1..c4: loss weights (c4 = torque-space imitation); reduction: "sum" (paper) or "mean" (per-trajectory
    means summed over trajectories, like M1); rho_bound: γ in (0, 1], ρ(A_CL) < γ by construction;
    lyapunov: the weight Q of the certificate's P − A_CLᵀPA_CL = Q, the identity or a fitted buffer
    (:mod:`.lyapunov_weight`).
    """

    n_models: int
    n_x: int
    n_u: int
    n_z: int = 20
    hidden: tuple[int, ...] = (50, 50)
    activation: str = "relu"
    eps: float = 1e-8
    alpha_rec: float = 1e3
    decoder: str = "learned"
    anchor_decoder: bool = True
    init_range: tuple[float, float] = (0.0, 1.0)
    seed: int | tuple[int, ...] = 0
    gain: str = "S"
    alpha: AlphaConfig = field(default_factory=AlphaConfig)
    c1: float = 1.0
    c2: float = 1.0
    c3: float = 1.0
    c4: float = 0.0
    reduction: str = "sum"
    rho_bound: float = 1.0
    lyapunov: str = "identity"

    def __post_init__(self) -> None:
        normalise_fields(self)
        if isinstance(self.alpha, dict):
            self.alpha = AlphaConfig(**self.alpha)
        validate_common(self)
        if not 1 <= self.n_u <= self.n_z:
            raise ConfigError(f"n_u={self.n_u} must be in [1, n_z={self.n_z}]")
        if self.gain not in GAINS:
            raise ConfigError(f"unknown gain parameter {self.gain!r}; valid: {list(GAINS)}")
        if self.reduction not in REDUCTIONS:
            raise ConfigError(f"unknown reduction {self.reduction!r}; valid: {list(REDUCTIONS)}")
        if self.lyapunov not in LYAPUNOV_WEIGHTS:
            raise ConfigError(f"unknown Lyapunov weight {self.lyapunov!r}; valid: {list(LYAPUNOV_WEIGHTS)}")
        if not 0 < self.rho_bound <= 1:
            raise ConfigError(f"rho_bound must be in (0, 1], got {self.rho_bound}")
        if min(self.c1, self.c2, self.c3, self.c4) < 0:
            raise ConfigError(f"loss weights must be >= 0, got c1..c4 = {self.c1}, {self.c2}, {self.c3}, {self.c4}")

    def seeds(self) -> tuple[int, ...]:
        """One seed per model."""
        return seeds_of(self)


class M2(LiftedModel):
    """Batch of E stabilizable Koopman models with pre-feedback α.

    Parameters: L (E, 2N, 2N), R (E, N, N), B (E, N, m), G (E, m, N) (S or K, per config.gain),
    φ_NN, φ_L and α networks; buffers alpha.u_eq (E, m) and, with a fitted Lyapunov weight,
    lyapunov_Q (E, N, N) (the identity until :meth:`set_lyapunov_weight`).
    """

    name = "m2"

    def __init__(self, config: M2Config):
        super().__init__()
        self.config = config
        n, m, E = config.n_z, config.n_u, config.n_models
        gens = make_generators(config.seeds())
        lo, hi = config.init_range
        self.L = nn.Parameter(batched_uniform((2 * n, 2 * n), lo, hi, gens, E))
        self.R = nn.Parameter(batched_uniform((n, n), lo, hi, gens, E))
        self.B = nn.Parameter(batched_uniform((n, m), lo, hi, gens, E))
        self.G = nn.Parameter(batched_uniform((m, n), lo, hi, gens, E))
        self._build_lifting(gens)
        self.alpha = Alpha(config.alpha, E, config.n_x, m, gens)
        if config.lyapunov == "fitted":
            self.register_buffer("lyapunov_Q", torch.eye(n, dtype=torch.float64).expand(E, n, n).clone())

    def lyapunov_weight(self) -> torch.Tensor:
        """Q (E, N, N) of the certificate's Lyapunov equation P − A_CLᵀ P A_CL = Q."""
        if self.config.lyapunov == "fitted":
            return self.lyapunov_Q
        n = self.config.n_z
        return torch.eye(n, dtype=torch.float64).expand(self.n_models, n, n)

    @torch.no_grad()
    def set_lyapunov_weight(self, Q: torch.Tensor) -> None:
        """Store Q (E, N, N), symmetric positive definite (ConfigError without a fitted weight)."""
        if self.config.lyapunov != "fitted":
            raise ConfigError("this M2 keeps the identity Lyapunov weight (config lyapunov='identity')")
        self.lyapunov_Q.copy_(torch.as_tensor(Q, dtype=torch.float64))

    def matrices(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(A (E, N, N), B (E, N, m), K (E, m, N), A_CL (E, N, N)) with A + BK = A_CL Schur."""
        c = self.config
        return stabilizable_triple(self.L, self.R, self.B, self.G, c.eps, gain=c.gain, rho_bound=c.rho_bound)

    def step(self, z: torch.Tensor, v: torch.Tensor | None = None) -> torch.Tensor:
        """z_{t+1} = A z + B v: z (E, ..., N), v (E, ..., m); v = None -> closed loop A_CL z."""
        A, B, _, A_cl = self.matrices()
        return apply_matrix(A_cl, z) if v is None else apply_matrix(A, z) + apply_matrix(B, v)

    def policy(self, x: torch.Tensor) -> torch.Tensor:
        """Deployed torque u = α(x, K φ(x)): (E, ..., n_x) -> (E, ..., m)."""
        return self.policy_fn()(x)

    def policy_fn(self):
        """:meth:`policy` as a function of x with K computed once (the current parameters): for the
        many calls of a closed-loop rollout, differentiable in every parameter."""
        K = self.matrices()[2]
        return lambda x: self.alpha(x, apply_matrix(K, self.encode(x)))

    def simulate(self, x0: torch.Tensor, T: int) -> torch.Tensor:
        """Model closed loop x_t = φ_L(A_CL^t φ(x0)), t = 0..T-1: x0 (E, B, n_x) -> (E, B, T, n_x)."""
        return self.decode(power_rollout(self.matrices()[3], self.encode(x0), T))

    def _check_u(self, U: torch.Tensor | None, X: torch.Tensor, mask: torch.Tensor, name: str) -> torch.Tensor:
        want = (*X.shape[:-1], self.config.n_u)
        if U is None or tuple(U.shape) != want or U.dtype != torch.float64:
            got = None if U is None else (U.dtype, tuple(U.shape))
            raise DataShapeError(f"{name} must be float64 of shape {want} (torque at every sample), got {got}")
        U = torch.where(mask.unsqueeze(-1), U, torch.zeros((), dtype=U.dtype))
        if not bool(torch.isfinite(U).all()):
            raise DataShapeError(f"{name} has non-finite values at valid samples")
        return U

    def loss_terms(
        self,
        X: torch.Tensor,
        mask: torch.Tensor | None = None,
        *,
        U: torch.Tensor | None = None,
        U_label: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Per-model loss terms, each (E,) (see module docstring).

        X: (E, B, T, n_x) states; U: (E, B, T, m) executed torques (required); U_label: (E, B, T, m)
        expert labels for the imitation terms (default U); mask: (E, B, T) bool or None.
        Keys: se, sl_dyn, sl_imit, re, u_imit, total.
        """
        X, mask = check_trajectories(X, mask, self.n_models, self.config.n_x)
        U = self._check_u(U, X, mask, "U")
        UL = U if U_label is None else self._check_u(U_label, X, mask, "U_label")
        A, B, K, A_cl = self.matrices()
        Z = self.encode(X)
        V = self.alpha.inverse(X, U)
        VL = V if U_label is None else self.alpha.inverse(X, UL)
        pair = mask[..., 1:] & mask[..., :-1]
        z0, z1 = Z[:, :, :-1], Z[:, :, 1:]
        KZ = apply_matrix(K, Z)
        red, c = (lambda e, msk: reduce_masked(e.sum(-1), msk, self.config.reduction)), self.config
        t = {
            "se": red((z1 - apply_matrix(A, z0) - apply_matrix(B, V[:, :, :-1])) ** 2, pair),
            "sl_dyn": red((z1 - apply_matrix(A_cl, z0)) ** 2, pair),
            "sl_imit": red((VL - KZ) ** 2, mask),
            "re": red((X - self.decode(Z)) ** 2, mask),
            "u_imit": red((UL - self.alpha(X, KZ)) ** 2, mask),
        }
        t["total"] = (
            c.c1 * t["se"] + c.c2 * (t["sl_dyn"] + t["sl_imit"]) + c.c3 * c.alpha_rec * t["re"] + c.c4 * t["u_imit"]
        )
        return t

    def loss(
        self,
        X: torch.Tensor,
        mask: torch.Tensor | None = None,
        *,
        U: torch.Tensor | None = None,
        U_label: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Scalar total loss summed over models (see loss_terms)."""
        return self.loss_terms(X, mask, U=U, U_label=U_label)["total"].sum()

    @torch.no_grad()
    def set_matrices(self, A: torch.Tensor, B: torch.Tensor, K: torch.Tensor, *, norm: float = 1.0) -> None:
        """Overwrite (L, R, B, G) to reproduce A (E, N, N), B (E, N, m), K (E, m, N); ρ(A + BK) < rho_bound."""
        L, R, Bt, S = converse_stabilizable(A, B, K, self.config.eps, norm=norm, rho_bound=self.config.rho_bound)
        self.L.copy_(L)
        self.R.copy_(R)
        self.B.copy_(Bt)
        self.G.copy_(S if self.config.gain == "S" else torch.as_tensor(K, dtype=torch.float64))

    def certificate(self) -> dict:
        """JSON-serialisable stability certificate per model (see certificate.py)."""
        from .certificate import certificate

        return certificate(self)
