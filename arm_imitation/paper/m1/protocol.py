"""The LASA leave-one-out protocol of M1 (docs/method.md, "LASA protocol for M1"): folds and scoring.

State x = [pos; vel] (mm, mm/s) on the authors' 0.05 s grid (``lasa.state_authors``); fold k of a
shape trains on its 6 other demos and tests on demo k; each state dimension is divided by its max
|value| over the fold's training demos; a model is simulated from the test demo's first state for as
many samples as the test demo has, mapped back to mm / mm/s, and scored with
NSE = Σ_t |x̂_t − x̃_t|² / Σ_t |x̃_t|² over the stacked [pos; vel]. Shared by SKEL (``skel``) and the
LKIS/SOC baselines. Pure maths: no mujoco, mcap, rerun or matplotlib.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from arm_imitation.errors import ConfigError
from arm_imitation.eval.scoring import nse
from arm_imitation.koopman.m1 import M1
from arm_imitation.koopman.rollout import power_rollout
from arm_imitation.task import lasa

N_X = 4
FOLDS = tuple(range(lasa.N_DEMOS))


@dataclass(frozen=True)
class FoldData:
    """One leave-one-out fit. train: 6 arrays (T_j, 4), scaled (dimensionless); test: (T, 4) in
    mm, mm/s; scale: (4,) divisor per state dimension (mm, mm, mm/s, mm/s)."""

    shape: str
    fold: int
    scale: np.ndarray
    train: tuple[np.ndarray, ...]
    test: np.ndarray


def make_fold(shape: str, fold: int) -> FoldData:
    """FoldData for ``shape`` with demo ``fold`` (0..6) held out."""
    lasa.check_shape_name(shape)
    if fold not in FOLDS:
        raise ConfigError(f"fold must be the index of the held-out demo, one of {list(FOLDS)}; got {fold!r}")
    states = [lasa.state_authors(d) for d in lasa.load_shape(shape).demos]
    train = [x for i, x in enumerate(states) if i != fold]
    scale = np.abs(np.concatenate(train)).max(axis=0)
    return FoldData(shape, fold, scale, tuple(x / scale for x in train), states[fold])


def make_folds(shapes: Sequence[str], folds: Sequence[int] = FOLDS) -> list[FoldData]:
    """All (shape, fold) fits, shape-major."""
    return [make_fold(s, k) for s in shapes for k in folds]


def fit_seed(base_seed: int, shape: str, fold: int) -> int:
    """Seed of one fit's initial parameters: independent of batching and of which folds run."""
    return int(base_seed) * 1000 + lasa.SHAPES.index(shape) * lasa.N_DEMOS + int(fold)


@torch.no_grad()
def simulate(model: M1, folds: Sequence[FoldData], x0: np.ndarray, steps: int) -> np.ndarray:
    """Open-loop simulation x̂_t = φ_L(A^t φ(x0 / scale)) · scale, t = 0..steps-1.

    x0: (E, B, 4) starts in mm, mm/s (E = len(folds)) -> (E, B, steps, 4) in mm, mm/s.
    """
    scale = torch.from_numpy(np.stack([f.scale for f in folds]))[:, None, None, :]
    z0 = model.encode(torch.as_tensor(x0, dtype=torch.float64) / scale[:, :, 0])
    return (model.decode(power_rollout(model.A(), z0, steps)) * scale).numpy()


def pos_rmse(pred: np.ndarray, true: np.ndarray) -> float:
    """sqrt(mean_t |p̂_t − p̃_t|²) over the position columns 0..1, in mm."""
    return float(np.sqrt(((pred[:, :2] - true[:, :2]) ** 2).sum(-1).mean()))


def score(model: M1, folds: Sequence[FoldData]) -> list[dict]:
    """Per fold: test NSE, position RMSE (mm), spectral radius of A, and train_nse (mean over the 6
    training demos of each demo's NSE when simulated from its own first state)."""
    t_test = max(len(f.test) for f in folds)
    x_test = simulate(model, folds, np.stack([f.test[0] for f in folds])[:, None], t_test)[:, 0]
    t_train = max(len(x) for f in folds for x in f.train)
    x0_train = np.stack([[x[0] * f.scale for x in f.train] for f in folds])
    x_train = simulate(model, folds, x0_train, t_train)
    rho = torch.linalg.eigvals(model.A().detach()).abs().amax(-1).numpy()
    out = []
    for e, f in enumerate(folds):
        T = len(f.test)
        train = [nse(x_train[e, j, : len(x)], x * f.scale) for j, x in enumerate(f.train)]
        out.append(
            {
                "shape": f.shape,
                "fold": f.fold,
                "nse": nse(x_test[e, :T], f.test),
                "pos_rmse_mm": pos_rmse(x_test[e, :T], f.test),
                "spectral_radius": float(rho[e]),
                "train_nse": float(np.mean(train)),
                "n_test_samples": T,
            }
        )
    return out


def perturbed_starts(fold: FoldData, half_width_mm: float, n_side: int = 3) -> np.ndarray:
    """(n_side², 4) starts on an n_side × n_side grid over the square of half-width ``half_width_mm``
    centred on the test demo's first position; velocity = the test demo's first velocity."""
    offsets = np.linspace(-half_width_mm, half_width_mm, n_side)
    grid = np.array([(dx, dy) for dy in offsets for dx in offsets])
    starts = np.repeat(fold.test[:1], len(grid), axis=0)
    starts[:, :2] += grid
    return starts


def perturbed_rollouts(
    model: M1, folds: Sequence[FoldData], e: int, half_width_mm: float, horizon: float = 2.0
) -> dict:
    """Fig. 3-style rollouts of fit ``e`` of a batch: from the test start and from a grid of
    perturbed starts, for ceil(horizon × T_test) steps. Returns test (T, 4), pred (T', 4),
    perturbed (9, T', 4) (mm, mm/s) and final_dist_mm (9,) = |p̂| at the last step (goal = origin)."""
    fold = folds[e]
    steps = int(math.ceil(horizon * len(fold.test)))
    starts = np.concatenate([fold.test[:1], perturbed_starts(fold, half_width_mm)])
    x0 = np.zeros((len(folds), len(starts), N_X))
    x0[e] = starts
    sims = simulate(model, folds, x0, steps)[e]
    return {
        "test": fold.test,
        "pred": sims[0],
        "perturbed": sims[1:],
        "final_dist_mm": np.linalg.norm(sims[1:, -1, :2], axis=-1),
    }
