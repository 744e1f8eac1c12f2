"""Benchmark: time to train one shape with M2 (train-policy's default settings) on T threads.

Prints iterations, training wall time, ms/iteration, the final loss, and the iteration/time at which
the loss first came within 5 % / 1 % of its final value. The machine's cores may be shared: the
figures are wall-clock and noisy.

    python tools/bench_train.py [--demos DIR/<Shape>] [--threads 1] [--max-iters N]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from arm_imitation.learn.config import TrainSettings
from arm_imitation.learn.training import train


def record_default(shape: str) -> Path:
    from arm_imitation.data.recorder import DemoRecorder
    from arm_imitation.data.settings import RecordConfig

    root = Path(tempfile.mkdtemp(prefix="bench_train_demos_"))
    rec = DemoRecorder(RecordConfig())
    for k in range(7):
        rec.record(shape, k, root)
    return root / shape


def first_within(history: list[dict], frac: float) -> int:
    final = history[-1]["total"]
    return next(r["step"] for r in history if r["total"] <= final * (1 + frac))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--demos", type=Path, help="DIR/<Shape> (default: record Angle with record-demos defaults)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--max-iters", type=int, help="iterations of the first fit (default: train-policy's)")
    p.add_argument("--decoder", default="learned", choices=("learned", "projection"))
    p.add_argument("--alpha", default="coupling", choices=("coupling", "linear"))
    p.add_argument("--method", default="m2", choices=("m2", "bc"))
    p.add_argument("--lr", type=float, default=TrainSettings.lr)
    args = p.parse_args()
    demos = args.demos or record_default("Angle")
    out = Path(tempfile.mkdtemp(prefix="bench_train_run_")) / "run"
    s = TrainSettings(
        demo_dir=demos,
        out=out,
        threads=args.threads,
        max_iters=args.max_iters,
        decoder=args.decoder,
        alpha=args.alpha,
        method=args.method,
        lr=args.lr,
        progress=False,
    )
    code, m = train(s)
    hist, ms = m["loss_history"], m["ms_per_iter"]
    held = m["imitation"]["heldout"]["all"]
    print(
        f"shape {demos.name}, {args.method} {args.alpha} decoder={args.decoder}, lr={args.lr}, threads={args.threads}"
    )
    print(
        f"status {m['status']}: {m['iterations']} iterations, {m['wall_time_s']:.1f} s training "
        f"(+{m['setup_s']:.1f} s data/setup), {ms:.1f} ms/iteration wall; process CPU "
        f"{m['cpu_time_s']:.1f} s = {m['cpu_ms_per_iter']:.1f} ms/iteration (all threads)"
    )
    print(
        f"final loss {hist[-1]['total']:.5g}; held-out torque RMSE {held['rmse_nm']:.4f} N·m; loss every 300 it: "
        + ", ".join(f"{r['total']:.4g}" for r in hist[::30])
    )
    for frac in (0.05, 0.01):
        it = first_within(hist, frac)
        print(f"loss within {frac:.0%} of final at iteration {it} (~{it * ms / 1e3:.1f} s)")
    return code


if __name__ == "__main__":
    sys.exit(main())
