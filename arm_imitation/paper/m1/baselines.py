"""LKIS and SOC baselines on the M1 LASA protocol (paper Fig. 4): runners of ``paper.m1.methods``.

Same protocol, folds, seeds (fit_seed), packing, scoring and record fields as "skel".
LKIS: same φ / φ_L sizes as SKEL (N = 20, (50, 50) ReLU, alpha_rec = 1e3), same identity decoder
init, same Adam + cosine schedule; K frozen from the fold's full training set after training.
SOC: fixed lifting ("poly" degree 2 by default: z = [x; degree-2 monomials], N = 14; or "state": z = x);
--epochs is its iteration cap (pass --epochs 2000; the benchmark's default 400 is SKEL's). Run with --threads 1:
its many small batched SVDs ran ~6x slower with 2 threads on the shared cores.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

from arm_imitation.errors import ConfigError
from arm_imitation.koopman.lkis import LKIS, LKISConfig, LKISTrainConfig, train_lkis
from arm_imitation.koopman.soc import SOC, SOCConfig
from arm_imitation.paper.m1.protocol import N_X, FoldData, fit_seed, score
from arm_imitation.paper.m1.runner import BenchmarkRun, run_batched
from arm_imitation.paper.m1.skel import FitExecution, identity_decoder_init, pack


@dataclass
class LkisBenchConfig(FitExecution):
    """LKIS on LASA (execution fields: ``FitExecution``)."""

    epochs: int = 400
    lr: float = 3e-3
    lr_final_ratio: float = 1e-3
    decoder_init: str = "identity"
    identity_offset: float = 3.0
    ridge: float = 1e-6
    n_z: int = 20
    hidden: tuple[int, ...] = (50, 50)
    alpha_rec: float = 1e3

    def __post_init__(self) -> None:
        self.check_execution()
        if self.decoder_init not in ("identity", "default"):
            raise ConfigError(f"unknown decoder_init {self.decoder_init!r}; valid: ['identity', 'default']")
        self.hidden = tuple(int(h) for h in self.hidden)


@dataclass
class SocBenchConfig(FitExecution):
    """SOC on LASA: epochs = the fast-gradient iteration cap; lifting "poly" (degree) | "state".
    Execution fields: ``FitExecution``."""

    epochs: int = 2000
    lifting: str = "poly"
    degree: int = 2

    def __post_init__(self) -> None:
        self.check_execution()
        SOCConfig(n_models=1, n_x=N_X, lifting=self.lifting, degree=self.degree, iters=self.epochs)  # validates


def _lkis_model(sub: list[FoldData], cfg: LkisBenchConfig) -> LKIS:
    seeds = tuple(fit_seed(cfg.seed, f.shape, f.fold) for f in sub)
    return LKIS(
        LKISConfig(
            n_models=len(sub),
            n_x=N_X,
            n_z=cfg.n_z,
            hidden=cfg.hidden,
            alpha_rec=cfg.alpha_rec,
            ridge=cfg.ridge,
            seed=seeds,
        )
    )


def _scored(model, sub: list[FoldData], t0: float, final_loss: float) -> tuple[list[dict], dict, float]:
    seconds = time.perf_counter() - t0
    recs = [{**r, "final_loss": float(final_loss)} for r in score(model, sub)]
    return recs, {k: v.detach().clone() for k, v in model.state_dict().items()}, seconds


def _lkis_batch(sub: list[FoldData], cfg: LkisBenchConfig, desc: str) -> tuple[list[dict], dict, float]:
    """Train, freeze and score one batched LKIS (a sweep task)."""
    X, mask = pack(sub)
    model = _lkis_model(sub, cfg)
    if cfg.decoder_init == "identity":
        identity_decoder_init(model, cfg.identity_offset)
    t0 = time.perf_counter()
    hist = train_lkis(model, X, mask, LKISTrainConfig(cfg.epochs, cfg.lr, cfg.lr_final_ratio))
    return _scored(model, sub, t0, hist[-1])


def _soc_model(sub: list[FoldData], cfg: SocBenchConfig) -> SOC:
    return SOC(SOCConfig(n_models=len(sub), n_x=N_X, lifting=cfg.lifting, degree=cfg.degree, iters=cfg.epochs))


def _soc_batch(sub: list[FoldData], cfg: SocBenchConfig, desc: str) -> tuple[list[dict], dict, float]:
    """Fit and score one batched SOC (a sweep task)."""
    X, mask = pack(sub)
    model = _soc_model(sub, cfg)
    t0 = time.perf_counter()
    hist = model.fit(X, mask)
    return _scored(model, sub, t0, hist[-1])


def run_lkis(folds: Sequence[FoldData], cfg: LkisBenchConfig) -> BenchmarkRun:
    """Train, freeze and score one batched LKIS per batch of folds."""
    return run_batched("lkis", folds, cfg, _lkis_batch, _lkis_model)


def run_soc(folds: Sequence[FoldData], cfg: SocBenchConfig) -> BenchmarkRun:
    """Fit and score one batched SOC per batch of folds."""
    return run_batched("soc", folds, cfg, _soc_batch, _soc_model)
