"""Running the M1 LASA benchmark: batching folds into batched fits, the SKEL runner, aggregates.

A runner ``run(folds, config) -> BenchmarkRun`` fits every fold and scores it; the registry of
runners is :mod:`arm_imitation.paper.m1.methods`.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from arm_imitation.errors import ConfigError
from arm_imitation.koopman.m1 import M1
from arm_imitation.paper.m1.protocol import FoldData, fit_seed, score
from arm_imitation.paper.m1.skel import SkelConfig, build_model, train_skel
from arm_imitation.sweep.runner import RunnerConfig, Task, run
from arm_imitation.sweep.store import job_key


def plan_batches(folds: Sequence[FoldData], batch_size: int) -> list[list[int]]:
    """Fold indices in ceil(n / batch_size) batches of near-equal size, grouped by the length of
    each fold's longest training demo (so little padding), longest first."""
    order = sorted(range(len(folds)), key=lambda i: -max(len(x) for x in folds[i].train))
    n = math.ceil(len(order) / batch_size)
    return [[int(i) for i in chunk] for chunk in np.array_split(np.array(order), n)]


@dataclass
class BenchmarkRun:
    """records: one dict per fit (input order); models: (batched model, fold indices) per batch;
    wall_seconds: wall time of the whole run (training + scoring, all batches)."""

    records: list[dict]
    models: list[tuple[M1, list[int]]] = field(default_factory=list)
    wall_seconds: float = 0.0


def _skel_batch(folds: list[FoldData], cfg: SkelConfig, desc: str) -> tuple[list[dict], dict, float]:
    """Train + score one batch (a sweep task): (records, state_dict, training seconds)."""
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    model, history = train_skel(folds, cfg, desc=desc)
    seconds = time.perf_counter() - t0
    recs = [{**r, "final_loss": float(history[-1])} for r in score(model, folds)]
    return recs, {k: v.detach().clone() for k, v in model.state_dict().items()}, seconds


def _runner(cfg) -> RunnerConfig:
    """In this process for one worker and no cluster; else Ray (local with cfg.workers CPUs, or cfg.address)."""
    cluster = cfg.address or os.environ.get("RAY_ADDRESS")
    backend = "inline" if cfg.workers == 1 and not cluster else "ray"
    return RunnerConfig(workers=cfg.workers, address=cfg.address, retries=1, backend=backend, progress=False)


def run_batched(method: str, folds: Sequence[FoldData], cfg, fit: Callable, build: Callable) -> BenchmarkRun:
    """Fit every batch of ``folds`` as one sweep task ``fit(sub, cfg, desc) -> (records, state, seconds)``
    and gather the scored records and the models (``build(sub, cfg)`` loaded with each batch's state).

    train_seconds of a fit = the training time of its batch / number of fits in that batch; batches
    may overlap in time, so see ``BenchmarkRun.wall_seconds`` for the total.
    """
    start = time.perf_counter()
    batches = plan_batches(folds, cfg.batch_size)
    tasks = []
    for b, idx in enumerate(batches):
        desc = f"{method} {b + 1}/{len(batches)} (E={len(idx)})"
        key = job_key([method, [(folds[i].shape, folds[i].fold) for i in idx]])
        tasks.append(Task(key, fit, ([folds[i] for i in idx], cfg, desc), desc))
    outcomes = run(tasks, _runner(cfg))
    bad = [o for o in outcomes if not o.ok]
    if bad:
        raise ConfigError(f"{len(bad)} of {len(tasks)} {method} batches failed; the first:\n{bad[0].error}")
    records: list[dict] = [{}] * len(folds)
    result = BenchmarkRun(records=records)
    for b, (idx, o) in enumerate(zip(batches, outcomes)):
        recs, state, seconds = o.value
        model = build([folds[i] for i in idx], cfg)
        model.load_state_dict(state)
        result.models.append((model, idx))
        for i, r in zip(idx, recs):
            records[i] = {
                **r,
                "method": method,
                "seed": fit_seed(cfg.seed, r["shape"], r["fold"]),
                "epochs": cfg.epochs,
                "batch": b,
                "batch_size": len(idx),
                "train_seconds": seconds / len(idx),
            }
    result.wall_seconds = time.perf_counter() - start
    return result


def run_skel(folds: Sequence[FoldData], cfg: SkelConfig) -> BenchmarkRun:
    """Train and score every fold in batched SKEL models."""
    return run_batched("skel", folds, cfg, _skel_batch, build_model)


def summarize(records: Sequence[dict]) -> dict:
    """Aggregate: overall median/mean/max NSE, count NSE > 1, median/mean position RMSE (mm),
    median train NSE, max spectral radius, and per shape: n, median, IQR (q25, q75), max test NSE."""
    nses = np.array([r["nse"] for r in records])
    rmse = np.array([r["pos_rmse_mm"] for r in records])
    per_shape = {}
    for s in dict.fromkeys(r["shape"] for r in records):
        v = np.array([r["nse"] for r in records if r["shape"] == s])
        per_shape[s] = {
            "n": int(v.size),
            "median": float(np.median(v)),
            "q25": float(np.quantile(v, 0.25)),
            "q75": float(np.quantile(v, 0.75)),
            "max": float(v.max()),
        }
    return {
        "count": int(nses.size),
        "nse_median": float(np.median(nses)),
        "nse_mean": float(nses.mean()),
        "nse_max": float(nses.max()),
        "n_nse_above_1": int((nses > 1).sum()),
        "pos_rmse_mm_median": float(np.median(rmse)),
        "pos_rmse_mm_mean": float(rmse.mean()),
        "train_nse_median": float(np.median([r["train_nse"] for r in records])),
        "spectral_radius_max": float(max(r["spectral_radius"] for r in records)),
        "per_shape": per_shape,
    }
