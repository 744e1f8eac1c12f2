"""The one optimisation loop of the package: full-batch Adam with a learning-rate schedule.

Every model here is trained by :func:`run`: train-policy's M2 and BC (linear warm-up, plateau early
stopping, interrupt and exact resume through :class:`LoopState`), and the SKEL / LKIS fits of the
LASA benchmark (warm-up + cosine schedule, fixed epoch budget, :func:`adam_full_batch`). The loop is
deterministic: the same model, data and thread count give bitwise-identical parameters.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import torch

from arm_imitation.errors import ConfigError

STATUSES = ("running", "converged", "max_iters", "interrupted")


def warmup_cosine(epoch: int, epochs: int, warmup_epochs: int = 0, final_ratio: float = 1e-3) -> float:
    """Learning-rate multiplier at ``epoch`` (0-based): (epoch + 1) / warmup_epochs during warm-up,
    then a cosine from 1 (first epoch after warm-up) to ``final_ratio`` (epoch ``epochs − 1``)."""
    if epoch < warmup_epochs:
        return (epoch + 1) / warmup_epochs
    frac = (epoch - warmup_epochs) / max(epochs - 1 - warmup_epochs, 1)
    return final_ratio + 0.5 * (1.0 - final_ratio) * (1.0 + math.cos(math.pi * frac))


@dataclass
class LoopConfig:
    """lr: Adam step size, times ``schedule(step)`` — by default a linear ramp over the first ``warmup``
    iterations (so Adam's first, lr-sized steps do not throw away a least-squares start); max_iters:
    iteration budget; patience: iterations without a relative improvement of min_delta in the total
    loss before stopping (0 disables early stopping); log_every: history interval; stop_after: test
    hook — act as if interrupted once this many iterations are done; progress: show a tqdm bar
    (``desc``, ``unit``); finite: raise FloatingPointError as soon as the loss is not finite;
    check / check_every: ``check(state)`` runs after every ``check_every``-th iteration (counted by
    ``state.step``) and at the end of the budget, and returning True stops the loop as converged
    (e.g. validation with early stopping)."""

    lr: float = 1e-2
    max_iters: int = 1500
    patience: int = 200
    min_delta: float = 1e-3
    warmup: int = 100
    log_every: int = 10
    stop_after: int | None = None
    progress: bool = True
    schedule: Callable[[int], float] | None = None
    finite: bool = True
    desc: str | None = None
    unit: str = "it"
    check: Callable[[LoopState], bool] | None = None
    check_every: int = 0

    def __post_init__(self) -> None:
        if not (
            self.lr > 0
            and self.max_iters >= 1
            and self.patience >= 0
            and self.min_delta >= 0
            and self.log_every >= 1
            and self.warmup >= 0
            and self.check_every >= 0
        ):
            raise ConfigError(
                f"need lr > 0, max_iters >= 1, patience >= 0, min_delta >= 0, log_every >= 1; "
                f"got lr={self.lr}, max_iters={self.max_iters}, patience={self.patience}, "
                f"min_delta={self.min_delta}, log_every={self.log_every}"
            )

    def lr_at(self, step: int) -> float:
        """Step size of iteration ``step`` (0-based)."""
        if self.schedule is not None:
            return self.lr * self.schedule(step)
        return self.lr * min(1.0, (step + 1) / self.warmup) if self.warmup else self.lr


@dataclass
class LoopState:
    """Everything of the loop that is not a tensor (JSON-serialisable)."""

    step: int = 0
    best: float = math.inf
    since_best: int = 0
    status: str = "running"
    elapsed_s: float = 0.0
    cpu_s: float = 0.0
    history: list[dict] = field(default_factory=list)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["best"] = None if math.isinf(self.best) else self.best
        return d

    @staticmethod
    def from_dict(d: dict) -> LoopState:
        best = math.inf if d.get("best") is None else float(d["best"])
        return LoopState(
            int(d["step"]),
            best,
            int(d["since_best"]),
            str(d["status"]),
            float(d["elapsed_s"]),
            float(d.get("cpu_s", 0.0)),
            list(d["history"]),
        )


def _record(state: LoopState, terms: dict[str, torch.Tensor]) -> dict:
    row = {"step": state.step}
    row.update({k: float(v.detach().sum()) for k, v in terms.items()})
    state.history.append(row)
    return row


def _plateau(state: LoopState, total: float, cfg: LoopConfig) -> bool:
    if cfg.finite and not math.isfinite(total):
        raise FloatingPointError(f"training loss became {total} at iteration {state.step}")
    if total < state.best * (1.0 - cfg.min_delta) or math.isinf(state.best):
        state.best, state.since_best = total, 0
    else:
        state.since_best += 1
    return cfg.patience > 0 and state.since_best >= cfg.patience


def _terms(out) -> dict[str, torch.Tensor]:
    return out if isinstance(out, dict) else {"total": out}


def _step(opt: torch.optim.Optimizer, loss_fn: Callable, lr: float) -> tuple[dict[str, torch.Tensor], float]:
    """One Adam step of size ``lr`` on the summed total loss: (terms, total before the step)."""
    for group in opt.param_groups:
        group["lr"] = lr
    opt.zero_grad(set_to_none=True)
    terms = _terms(loss_fn())
    total = terms["total"].sum()
    total.backward()
    opt.step()
    return terms, float(total.detach())


def _checked(state: LoopState, cfg: LoopConfig) -> bool:
    """Run ``cfg.check`` when it is due (every ``check_every`` steps and at the budget's end)."""
    if cfg.check is None or not cfg.check_every:
        return False
    if state.step % cfg.check_every and state.step != cfg.max_iters:
        return False
    return bool(cfg.check(state))


def _stopped(state: LoopState, cfg: LoopConfig, should_stop: Callable[[], bool] | None) -> bool:
    hook = cfg.stop_after is not None and state.step >= cfg.stop_after
    return hook or (should_stop is not None and should_stop())


def run(
    model: torch.nn.Module,
    opt: torch.optim.Optimizer,
    loss_fn: Callable[[], dict[str, torch.Tensor] | torch.Tensor],
    state: LoopState,
    cfg: LoopConfig,
    should_stop: Callable[[], bool] | None = None,
) -> LoopState:
    """Iterate Adam on ``loss_fn()["total"].sum()`` until max_iters, a plateau, or ``should_stop()``.

    loss_fn returns per-model loss terms (each (E,)) including "total", or the total itself.
    Mutates and returns ``state``.
    """
    from tqdm import tqdm

    t0, c0 = time.perf_counter(), time.process_time()
    bar = tqdm(
        total=cfg.max_iters,
        initial=state.step,
        disable=not cfg.progress,
        unit=cfg.unit,
        desc=cfg.desc,
        leave=False,
        dynamic_ncols=True,
    )
    state.status = "max_iters"
    if cfg.patience > 0 and state.since_best >= cfg.patience:  # resuming a run that had converged
        state.status = "converged"
    try:
        while state.status == "max_iters" and state.step < cfg.max_iters:
            if _stopped(state, cfg, should_stop):
                state.status = "interrupted"
                break
            terms, total = _step(opt, loss_fn, cfg.lr_at(state.step))
            done = _plateau(state, total, cfg)
            if state.step % cfg.log_every == 0 or done or state.step == cfg.max_iters - 1:
                row = _record(state, terms)
                bar.set_postfix({k: f"{v:.3g}" for k, v in row.items() if k != "step"}, refresh=False)
            state.step += 1
            bar.update(1)
            done = _checked(state, cfg) or done
            state.status = "converged" if done else state.status
    finally:
        bar.close()
        state.elapsed_s += time.perf_counter() - t0
        state.cpu_s += time.process_time() - c0
    return state


def adam_full_batch(
    model: torch.nn.Module,
    loss_fn: Callable[[], torch.Tensor],
    epochs: int,
    lr: float,
    lr_factor: Callable[[int], float],
    progress: str | None = None,
) -> list[float]:
    """Minimise ``loss_fn()`` (a scalar summed over the model's E batched models) for ``epochs``
    full-batch Adam steps of size lr · lr_factor(epoch), with no early stop; returns the loss per
    epoch / E. ``progress``: a progress-bar label (None: no bar)."""
    opt = torch.optim.Adam(model.parameters(), lr=lr * lr_factor(0))
    cfg = LoopConfig(
        lr=lr,
        max_iters=epochs,
        patience=0,
        log_every=1,
        schedule=lr_factor,
        finite=False,
        progress=progress is not None,
        desc=progress,
        unit="epoch",
    )
    state = run(model, opt, loss_fn, LoopState(), cfg)
    return [row["total"] / model.n_models for row in state.history]
