"""Full-batch Adam loop with plateau early stopping, progress bar, and exact interrupt/resume.

The loop is deterministic: the same model, data and thread count give bitwise-identical parameters.
Its whole state (parameters, Adam moments, torch RNG, step, plateau counters, loss history) is
captured by :func:`snapshot` and restored by :func:`restore`, so an interrupted run that is resumed
ends bitwise-identical to an uninterrupted one.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field

import torch

from arm_imitation.errors import CheckpointError, ConfigError

STATUSES = ("running", "converged", "max_iters", "interrupted")


@dataclass
class LoopConfig:
    """lr: Adam step size, ramped up linearly over the first ``warmup`` iterations (so Adam's
    first, lr-sized steps do not throw away a least-squares start); max_iters: iteration budget;
    patience: iterations without a relative
    improvement of min_delta in the total loss before stopping (0 disables early stopping);
    log_every: history interval; stop_after: test hook — act as if interrupted once this many
    iterations are done; progress: show a tqdm bar."""

    lr: float = 1e-2
    max_iters: int = 1500
    patience: int = 200
    min_delta: float = 1e-3
    warmup: int = 100
    log_every: int = 10
    stop_after: int | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        if not (
            self.lr > 0
            and self.max_iters >= 1
            and self.patience >= 0
            and self.min_delta >= 0
            and self.log_every >= 1
            and self.warmup >= 0
        ):
            raise ConfigError(
                f"need lr > 0, max_iters >= 1, patience >= 0, min_delta >= 0, log_every >= 1; "
                f"got lr={self.lr}, max_iters={self.max_iters}, patience={self.patience}, "
                f"min_delta={self.min_delta}, log_every={self.log_every}"
            )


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


class StopFlag:
    """Set from a signal handler (or by hand); the loop checks it between iterations."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum: int | None = None

    def set(self, signum: int | None = None) -> None:
        self.signum = signum
        self.event.set()

    def is_set(self) -> bool:
        return self.event.is_set()


@contextmanager
def interrupt_handlers(flag: StopFlag):
    """SIGINT/SIGTERM set ``flag`` (a second signal aborts at once); previous handlers restored after."""

    def handler(signum, _frame):
        if flag.is_set():
            raise KeyboardInterrupt
        flag.set(signum)

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    main = threading.current_thread() is threading.main_thread()
    if main:
        for s in old:
            signal.signal(s, handler)
    try:
        yield flag
    finally:
        if main:
            for s, h in old.items():
                signal.signal(s, h)


def snapshot(model: torch.nn.Module, opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    """(tensors, json) capturing model parameters, Adam state and the torch RNG."""
    tensors = {f"model.{k}": v.detach().clone() for k, v in model.state_dict().items()}
    sd = opt.state_dict()
    for idx, st in sd["state"].items():
        for key, val in st.items():
            tensors[f"optim.{idx}.{key}"] = val.detach().clone() if torch.is_tensor(val) else torch.tensor(val)
    tensors["rng.torch"] = torch.get_rng_state()
    groups = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()} for g in sd["param_groups"]]
    return tensors, {"param_groups": groups}


def restore(model: torch.nn.Module, opt: torch.optim.Optimizer, tensors: dict, meta: dict) -> None:
    """Inverse of :func:`snapshot` (CheckpointError when the tensors do not fit this model)."""
    model_sd = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
    try:
        model.load_state_dict(model_sd, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"resume state does not fit this model: {exc}") from None
    state: dict[int, dict] = {}
    for key, val in tensors.items():
        if key.startswith("optim."):
            _, idx, name = key.split(".", 2)
            state.setdefault(int(idx), {})[name] = val
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
    torch.set_rng_state(tensors["rng.torch"])


def _record(state: LoopState, terms: dict[str, torch.Tensor]) -> dict:
    row = {"step": state.step}
    row.update({k: float(v.detach().sum()) for k, v in terms.items()})
    state.history.append(row)
    return row


def _plateau(state: LoopState, total: float, cfg: LoopConfig) -> bool:
    if not math.isfinite(total):
        raise FloatingPointError(f"training loss became {total} at iteration {state.step}")
    if total < state.best * (1.0 - cfg.min_delta) or math.isinf(state.best):
        state.best, state.since_best = total, 0
    else:
        state.since_best += 1
    return cfg.patience > 0 and state.since_best >= cfg.patience


def run(
    model: torch.nn.Module,
    opt: torch.optim.Optimizer,
    loss_fn: Callable[[], dict[str, torch.Tensor]],
    state: LoopState,
    cfg: LoopConfig,
    flag: StopFlag | None = None,
) -> LoopState:
    """Iterate Adam on ``loss_fn()["total"].sum()`` until max_iters, a plateau, or an interrupt.

    loss_fn returns per-model loss terms (each (E,)), including "total". Mutates and returns state.
    """
    from tqdm import tqdm

    flag = flag or StopFlag()
    start, t0, c0 = state.step, time.perf_counter(), time.process_time()
    bar = tqdm(total=cfg.max_iters, initial=start, disable=not cfg.progress, unit="it", leave=False, dynamic_ncols=True)
    state.status = "running"
    if cfg.patience > 0 and state.since_best >= cfg.patience:  # resuming a run that had converged
        state.status = "converged"
        bar.close()
        return state
    try:
        while state.step < cfg.max_iters:
            if flag.is_set() or (cfg.stop_after is not None and state.step >= cfg.stop_after):
                state.status = "interrupted"
                break
            for group in opt.param_groups:
                group["lr"] = cfg.lr * min(1.0, (state.step + 1) / cfg.warmup) if cfg.warmup else cfg.lr
            opt.zero_grad(set_to_none=True)
            terms = loss_fn()
            total = terms["total"].sum()
            total.backward()
            opt.step()
            done = _plateau(state, float(total.detach()), cfg)
            if state.step % cfg.log_every == 0 or done or state.step == cfg.max_iters - 1:
                row = _record(state, terms)
                bar.set_postfix({k: f"{v:.3g}" for k, v in row.items() if k != "step"}, refresh=False)
            state.step += 1
            bar.update(1)
            if done:
                state.status = "converged"
                break
        else:
            state.status = "max_iters"
    finally:
        bar.close()
        state.elapsed_s += time.perf_counter() - t0
        state.cpu_s += time.process_time() - c0
    return state
