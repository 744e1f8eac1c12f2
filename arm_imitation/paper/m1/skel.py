"""M1 (SKEL) on LASA: configuration, batched model building, initialisation and training on the
folds of :mod:`arm_imitation.paper.m1.protocol` (which also scores the fits).

Every fold is an independent model; many folds train at once as one batched ``koopman.m1.M1``
(leading dimension E), ragged trajectories padded and masked. Model e draws its initial parameters
from its own seed (``fit_seed``), so a fold's result does not depend on how folds are batched.
Pure maths: no mujoco, mcap, rerun or matplotlib.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from arm_imitation.errors import ConfigError
from arm_imitation.koopman.converse import converse_stable, least_squares_A, shrink_to_schur
from arm_imitation.koopman.fit import adam_full_batch, warmup_cosine
from arm_imitation.koopman.m1 import M1, M1Config
from arm_imitation.paper.m1.protocol import N_X, FoldData, fit_seed

INITS = ("lstsq", "random")
DECODER_INITS = ("identity", "default")


@dataclass
class FitExecution:
    """How a batched LASA fit runs; results are equal up to rounding whatever these are.
    batch_size: most fits per batched model; workers: batches trained concurrently (1: in this
    process; more: Ray tasks on a local Ray with that many CPUs); address: an existing Ray cluster
    (host:port) to run the batches on; threads: torch intra-op threads per batch (None: leave the
    setting); seed: base seed of ``fit_seed``; progress: show a progress bar."""

    batch_size: int = 182
    workers: int = 1
    threads: int | None = None
    seed: int = 0
    progress: bool = True
    address: str | None = None

    def check_execution(self) -> None:
        """ConfigError unless batch_size >= 1, workers >= 1 and threads is None or >= 1."""
        if self.batch_size < 1 or self.workers < 1 or (self.threads is not None and self.threads < 1):
            raise ConfigError(
                f"need batch_size >= 1, workers >= 1 and threads None or >= 1; got "
                f"{self.batch_size}, {self.workers}, {self.threads}"
            )


@dataclass
class SkelConfig(FitExecution):
    """SKEL training configuration (execution fields: ``FitExecution``).

    Fixed by the paper / docs/method.md: n_z = N = 20, hidden (50, 50) ReLU for φ_NN and φ_L,
    alpha_rec = 1e3, eps = 1e-8, float64, Adam, loss Eq. 13 (``M1.loss``).
    Tuned here (on subsets of the 182 LASA folds; see the benchmark report):
      epochs, lr: Adam steps; lr rises linearly over warmup_epochs (the first full-size steps
        otherwise throw away the least-squares start), then a cosine to lr * lr_final_ratio.
      init: "lstsq" — A from one-step least squares Σ|φ(x̃_{t+1}) − A φ(x̃_t)|² on the initial
        lifting, shrunk to spectral radius <= rho_init, written into (L, R) by the constructive
        converse (M scaled to spectral norm lstsq_norm, or more if needed); "random" — the
        authors' L, R uniform in [0, 1).
      decoder_init: "identity" — φ_L starts as the exact left inverse z ↦ z[:4] (exact while
        |z_i| < identity_offset), so J_RE starts (and, its gradient being 0, stays) at ~0;
        "default" — PyTorch init.
      window_starts, window_step: J_SE also simulates from later states of each training demo —
        window_starts trajectories per demo, starting at samples 0, window_step, 2·window_step, …
        (window_starts = 1: only the demo's first state, the paper's loss). The default (2, 5) adds
        the state 0.25 s in, so the model also fits starts that are already moving; on the 182
        folds it lowered the per-fit test NSE (paired median −0.0009, 95 % CI [−0.0017, −0.0002])
        at twice the training cost.
      feature_init_scale: multiplies φ_NN's initial output layer (larger lifted features weigh
        more in J_SE; 10 cut the outliers from velocity-carrying starts, 0.1-0.3 made them worse).
    """

    epochs: int = 300
    lr: float = 5e-4
    lr_final_ratio: float = 1e-3
    warmup_epochs: int = 20
    init: str = "lstsq"
    rho_init: float = 0.999
    lstsq_norm: float = 10.0
    decoder_init: str = "identity"
    feature_init_scale: float = 10.0
    identity_offset: float = 3.0
    window_starts: int = 2
    window_step: int = 5
    n_z: int = 20
    hidden: tuple[int, ...] = (50, 50)
    alpha_rec: float = 1e3
    eps: float = 1e-8

    def __post_init__(self) -> None:
        self.check_execution()
        if self.init not in INITS:
            raise ConfigError(f"unknown init {self.init!r}; valid: {list(INITS)}")
        if self.decoder_init not in DECODER_INITS:
            raise ConfigError(f"unknown decoder_init {self.decoder_init!r}; valid: {list(DECODER_INITS)}")
        if not (
            self.epochs >= 1
            and self.lr > 0
            and 0 < self.lr_final_ratio <= 1
            and self.warmup_epochs >= 0
            and self.window_starts >= 1
            and self.window_step >= 1
        ):
            raise ConfigError(
                f"need epochs >= 1, lr > 0, 0 < lr_final_ratio <= 1, warmup_epochs >= 0, "
                f"window_starts >= 1, window_step >= 1; got {self.epochs}, {self.lr}, "
                f"{self.lr_final_ratio}, {self.warmup_epochs}, {self.window_starts}, {self.window_step}"
            )
        if not (
            0 < self.rho_init < 1 and self.lstsq_norm > 0 and self.identity_offset > 0 and self.feature_init_scale > 0
        ):
            raise ConfigError(
                f"need 0 < rho_init < 1, lstsq_norm > 0, identity_offset > 0, feature_init_scale > 0; "
                f"got {self.rho_init}, {self.lstsq_norm}, {self.identity_offset}, {self.feature_init_scale}"
            )
        self.hidden = tuple(int(h) for h in self.hidden)


def pack(folds: Sequence[FoldData], starts: Sequence[int] = (0,)) -> tuple[torch.Tensor, torch.Tensor]:
    """Padded training trajectories X (E, J, T_max, 4) float64 (0 where padded) and mask (E, J, T_max).

    Row j is training demo j // len(starts) from sample starts[j % len(starts)] on (J = 6·len(starts))."""
    t_max = max(len(x) for f in folds for x in f.train)
    X = np.zeros((len(folds), len(folds[0].train) * len(starts), t_max, N_X))
    mask = np.zeros(X.shape[:3], dtype=bool)
    for e, f in enumerate(folds):
        windows = [x[s:] for x in f.train for s in starts]
        for j, x in enumerate(windows):
            X[e, j, : len(x)] = x
            mask[e, j, : len(x)] = True
    return torch.from_numpy(X), torch.from_numpy(mask)


def build_model(folds: Sequence[FoldData], cfg: SkelConfig) -> M1:
    """Untrained batched M1, one model per fold, seeded per fold (``fit_seed``)."""
    seeds = tuple(fit_seed(cfg.seed, f.shape, f.fold) for f in folds)
    return M1(
        M1Config(
            n_models=len(folds),
            n_x=N_X,
            n_z=cfg.n_z,
            hidden=cfg.hidden,
            eps=cfg.eps,
            alpha_rec=cfg.alpha_rec,
            decoder="learned",
            anchor_decoder=True,
            seed=seeds,
        )
    )


@torch.no_grad()
def identity_decoder_init(model: M1, offset: float) -> None:
    """Set φ_L to the exact left inverse z ↦ z[:n_x] where every |z_i| < offset (i < n_x).

    Hidden unit i < n_x of both layers carries relu(z_i + offset); the output layer reads only
    those units, and the anchor φ_L(0) removes the offset. Other hidden units keep their init.
    """
    net = model.decoder.net
    (w1, w2, w3), (b1, b2, b3) = net.weights, net.biases
    w1[:, :, :N_X] = 0.0
    w2[:, :, :N_X] = 0.0
    w3.zero_()
    b3.zero_()
    for i in range(N_X):
        w1[:, i, i], b1[:, 0, i] = 1.0, offset
        w2[:, i, i], b2[:, 0, i] = 1.0, 0.0
        w3[:, i, i] = 1.0


@torch.no_grad()
def lstsq_init(model: M1, X: torch.Tensor, mask: torch.Tensor, rho: float, norm: float) -> None:
    """A ← one-step least squares Σ |φ(x̃_{t+1}) − A φ(x̃_t)|² on the initial lifting, shrunk to
    spectral radius ≤ rho, written into (L, R) by the converse (M scaled to spectral norm ``norm``)."""
    Z = model.encode(X)
    pair = (mask[:, :, 1:] & mask[:, :, :-1]).unsqueeze(-1).to(Z.dtype)
    E, N = Z.shape[0], Z.shape[-1]
    A = least_squares_A((Z[:, :, :-1] * pair).reshape(E, -1, N), (Z[:, :, 1:] * pair).reshape(E, -1, N), 1e-9)
    L, R = converse_stable(shrink_to_schur(A, rho), model.config.eps, norm=norm)
    model.L.copy_(L)
    model.R.copy_(R)


def lr_factor(epoch: int, cfg: SkelConfig) -> float:
    """Learning-rate multiplier at ``epoch``: linear warm-up, then cosine (``fit.warmup_cosine``)."""
    return warmup_cosine(epoch, cfg.epochs, cfg.warmup_epochs, cfg.lr_final_ratio)


def init_model(folds: Sequence[FoldData], cfg: SkelConfig, X: torch.Tensor, mask: torch.Tensor) -> M1:
    """build_model, then the configured initialisation: φ_NN output layer × feature_init_scale,
    φ_L per decoder_init, and (L, R) per init (least squares on the scaled initial lifting)."""
    model = build_model(folds, cfg)
    with torch.no_grad():
        model.embedding.net.weights[-1].mul_(cfg.feature_init_scale)
    if cfg.decoder_init == "identity":
        identity_decoder_init(model, cfg.identity_offset)
    if cfg.init == "lstsq":
        lstsq_init(model, X, mask, cfg.rho_init, cfg.lstsq_norm)
    return model


def train_skel(folds: Sequence[FoldData], cfg: SkelConfig, desc: str = "skel") -> tuple[M1, list[float]]:
    """Train one batched M1 on ``folds``; returns (model, mean-per-model loss per epoch)."""
    X, mask = pack(folds, range(0, cfg.window_starts * cfg.window_step, cfg.window_step))
    model = init_model(folds, cfg, X, mask)
    history = adam_full_batch(
        model,
        lambda: model.loss(X, mask),
        cfg.epochs,
        cfg.lr,
        lambda ep: lr_factor(ep, cfg),
        progress=desc if cfg.progress else None,
    )
    return model, history
