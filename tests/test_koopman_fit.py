"""koopman/fit.py: the warm-up + cosine schedule and the full-batch Adam loop."""

import math

import pytest
import torch

from arm_imitation.koopman.fit import adam_full_batch, warmup_cosine


@pytest.mark.parametrize("epochs,warmup,final", [(10, 0, 1e-3), (50, 7, 0.1), (3, 1, 0.5)])
def test_warmup_cosine_endpoints_and_monotone_decay(epochs, warmup, final):
    f = [warmup_cosine(e, epochs, warmup, final) for e in range(epochs)]
    assert f[:warmup] == pytest.approx([(e + 1) / warmup for e in range(warmup)])
    assert f[warmup] == pytest.approx(1.0) and f[-1] == pytest.approx(final)
    assert all(a >= b for a, b in zip(f[warmup:], f[warmup + 1 :]))
    mid = warmup + (epochs - 1 - warmup) / 2
    if mid.is_integer():
        assert f[int(mid)] == pytest.approx(final + 0.5 * (1 - final))


class Quadratic(torch.nn.Module):
    n_models = 2

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.tensor([3.0, -2.0], dtype=torch.float64))


def test_adam_full_batch_minimises_and_reports_per_model_loss():
    m = Quadratic()
    hist = adam_full_batch(m, lambda: (m.w**2).sum(), 300, 0.1, lambda ep: 1.0)
    assert len(hist) == 300
    assert hist[0] == pytest.approx((9 + 4) / 2) and float(m.w.detach().abs().max()) < 1e-2
    assert math.isfinite(hist[-1]) and hist[-1] < 1e-3 * hist[0]


def test_adam_full_batch_equals_adam_with_a_lambda_schedule_bitwise():
    """The shared loop reproduces torch's Adam + LambdaLR exactly (same parameters, same losses)."""
    sched = lambda ep: warmup_cosine(ep, 40, 5, 0.01)  # noqa: E731
    a, b = Quadratic(), Quadratic()
    hist = adam_full_batch(a, lambda: (a.w**4).sum(), 40, 0.05, sched)
    opt = torch.optim.Adam(b.parameters(), lr=0.05)
    lr = torch.optim.lr_scheduler.LambdaLR(opt, sched)
    ref = []
    for _ in range(40):
        opt.zero_grad(set_to_none=True)
        loss = (b.w**4).sum()
        loss.backward()
        opt.step()
        lr.step()
        ref.append(loss.item() / b.n_models)
    assert hist == ref and torch.equal(a.w, b.w)
