"""Interrupt and exact resume of a training run (the loop itself is :func:`arm_imitation.koopman.fit.run`).

The whole state of a run (parameters, Adam moments, torch RNG, and the loop's
:class:`~arm_imitation.koopman.fit.LoopState`) is captured by :func:`snapshot` and restored by
:func:`restore`, so an interrupted run that is resumed ends bitwise-identical to an uninterrupted
one. SIGINT/SIGTERM set a :class:`StopFlag` that the loop checks between iterations.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

import torch

from arm_imitation.errors import CheckpointError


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


def narrow_adam(opt: torch.optim.Adam, params, e: int) -> torch.optim.Adam:
    """Adam over ``params`` (the parameters of model ``e`` alone, in the same order as ``opt``'s) with
    ``opt``'s settings and its moments of model e (the leading dimension of every moment is the model)."""
    sd = opt.state_dict()
    pick = lambda v: (v[e : e + 1] if v.dim() else v).clone() if torch.is_tensor(v) else v  # noqa: E731
    state = {i: {k: pick(v) for k, v in st.items()} for i, st in sd["state"].items()}
    new = torch.optim.Adam(params, lr=opt.param_groups[0]["lr"])
    new.load_state_dict({"state": state, "param_groups": sd["param_groups"]})
    return new
