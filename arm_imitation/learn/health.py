"""Is a finished training call sound? Divergence and no-op detection before a run is committed.

:func:`baseline` is taken after the model's start (least-squares or random draw, or the resumed
state) and before the first iteration; :func:`check` compares the trained model with it and raises
:class:`~arm_imitation.errors.TrainingDivergedError`, listing every finding, when

* **no-op**: iterations ran but not one parameter changed (e.g. gradients so large that Adam's
  normalised step underflows to zero: ``--c4 1e300``);
* **non-finite**: a parameter is NaN or infinite, or the last logged loss is NaN, infinite or so large
  (``loss_ceiling``) that Adam's squared gradients overflow and freeze part of the model;
* **loss growth**: the last logged total loss exceeds ``loss_growth`` × the first (``--lr 1e6``);
* **held-out error**: the held-out torque RMSE (N·m, the expert's labels through the deployed
  torque) exceeds ``heldout_growth`` × its value at the start *and* ``heldout_floor`` × the RMS of
  the held-out expert torque (so a near-perfect start that gets merely good is not an error).

The start's held-out RMSE is kept in the resume state, so a resumed run is judged against the
model before its very first iteration. A call that runs no iteration (a resumed run that had
already converged) is not judged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from arm_imitation.errors import TrainingDivergedError


@dataclass(frozen=True)
class HealthLimits:
    """Thresholds of :func:`check` (ratios, dimensionless)."""

    loss_growth: float = 1e3
    heldout_growth: float = 10.0
    heldout_floor: float = 0.5
    loss_ceiling: float = 1e150  # a larger loss squares past float64's range inside Adam


@dataclass
class Baseline:
    """params: clones of every tensor (name -> tensor); step: the loop step the call starts at;
    heldout_rmse: held-out torque RMSE (N·m) of the model before its first iteration."""

    params: dict[str, torch.Tensor]
    step: int
    heldout_rmse: float


@torch.no_grad()
def heldout_rmse(kind, model: torch.nn.Module, data) -> float:
    """sqrt(mean_t |û_t − ũ_t|²) N·m over the held-out samples (the training ones if none are held out)."""
    t = data.heldout if len(data.heldout) else data.train
    x_n = torch.from_numpy(np.ascontiguousarray(t.x / data.norm.x_scale))[None]
    u = kind.torch_policy(model, x_n)[0].numpy() * data.norm.u_scale
    err = float(np.sum((u - t.u_expert) ** 2)) / max(len(t), 1)
    return math.sqrt(err) if math.isfinite(err) else math.inf


def baseline(kind, model: torch.nn.Module, data, step: int, saved: dict | None = None) -> Baseline:
    """The state :func:`check` compares against; ``saved``: the resume state's "health" record."""
    params = {k: v.detach().clone() for k, v in model.state_dict().items()}
    start = (saved or {}).get("initial_heldout_rmse_nm")
    start = float(start) if isinstance(start, (int, float)) else heldout_rmse(kind, model, data)
    return Baseline(params, step, start)


def _findings(kind, model, data, base: Baseline, history: list[dict], limits: HealthLimits) -> list[str]:
    now = model.state_dict()
    out = []
    if all(torch.equal(now[k], v) for k, v in base.params.items()):
        out.append("no parameter changed (the optimiser's steps were zero: check --lr and the loss weights c1..c4)")
    if not all(bool(torch.isfinite(v).all()) for v in now.values() if v.is_floating_point()):
        out.append("a parameter became NaN or infinite")
    if history and not abs(history[-1]["total"]) <= limits.loss_ceiling:
        out.append(
            f"the loss is {history[-1]['total']:.4g}, beyond what float64 gradients carry "
            "(a loss weight c1..c4 or the data overflows)"
        )
    elif history and history[-1]["total"] > limits.loss_growth * history[0]["total"]:
        out.append(f"the loss grew from {history[0]['total']:.4g} to {history[-1]['total']:.4g}")
    t = data.heldout if len(data.heldout) else data.train
    scale = float(np.sqrt(np.mean(np.sum(t.u_expert**2, axis=1)))) if len(t) else 0.0
    final = heldout_rmse(kind, model, data)
    if final > limits.heldout_growth * base.heldout_rmse and final > limits.heldout_floor * scale:
        out.append(
            f"the held-out torque RMSE rose from {base.heldout_rmse:.4g} to {final:.4g} N·m "
            f"(the expert's torque RMS is {scale:.4g} N·m)"
        )
    return out


def check(kind, model, data, base: Baseline, step: int, history: list[dict], limits: HealthLimits = HealthLimits()):
    """TrainingDivergedError listing every finding, when iterations ran since ``base`` (see module docstring)."""
    if step <= base.step:
        return
    found = _findings(kind, model, data, base, history, limits)
    if found:
        raise TrainingDivergedError(
            f"training after {step - base.step} iterations is unusable: " + "; ".join(found) + ". Nothing was written"
        )
