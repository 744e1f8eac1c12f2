"""Full-batch Adam with a warm-up + cosine learning-rate schedule (shared by SKEL and LKIS fits)."""

from __future__ import annotations

import math
from collections.abc import Callable

import torch


def warmup_cosine(epoch: int, epochs: int, warmup_epochs: int = 0, final_ratio: float = 1e-3) -> float:
    """Learning-rate multiplier at ``epoch`` (0-based): (epoch + 1) / warmup_epochs during warm-up,
    then a cosine from 1 (first epoch after warm-up) to ``final_ratio`` (epoch ``epochs − 1``)."""
    if epoch < warmup_epochs:
        return (epoch + 1) / warmup_epochs
    frac = (epoch - warmup_epochs) / max(epochs - 1 - warmup_epochs, 1)
    return final_ratio + 0.5 * (1.0 - final_ratio) * (1.0 + math.cos(math.pi * frac))


def adam_full_batch(
    model: torch.nn.Module,
    loss_fn: Callable[[], torch.Tensor],
    epochs: int,
    lr: float,
    lr_factor: Callable[[int], float],
    callback: Callable[[int, float], None] | None = None,
) -> list[float]:
    """Minimise ``loss_fn()`` (a scalar summed over the model's E batched models) with Adam, one
    full-batch step per epoch, step size lr · lr_factor(epoch). Returns the loss per epoch / E;
    callback(epoch, loss / E) runs after each epoch."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_factor)
    history: list[float] = []
    for ep in range(epochs):
        opt.zero_grad(set_to_none=True)
        loss = loss_fn()
        loss.backward()
        opt.step()
        sched.step()
        history.append(loss.item() / model.n_models)
        if callback is not None:
            callback(ep, history[-1])
    return history
