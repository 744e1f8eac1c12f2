"""Benchmark Policy.act (the deployment path) for batch sizes 1, 64 and 1024.

python tools/bench_policy.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from timing import best_per_call


def per_call_us(fn, reps: int) -> float:
    return 1e6 * best_per_call(fn, reps)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="train-policy run directories")
    args = p.parse_args(argv)
    from arm_imitation.learn.deploy import load_policy

    for run in args.runs:
        pol = load_policy(run)
        q_goal = np.asarray(pol.config["plant"]["q_goal"])
        rng = np.random.default_rng(0)
        parts = []
        for B in (1, 64, 1024):
            q, qd = q_goal + 0.1 * rng.normal(size=(B, 2)), rng.normal(size=(B, 2))
            us = per_call_us(lambda pol=pol, q=q, qd=qd: pol.act(q, qd), max(20, 20000 // B))
            parts.append(f"B={B}: {us:.1f} µs/call ({us / B:.2f} µs/state)")
        print(f"{run} [{pol.method} {pol.config.get('alpha') or ''}]: " + "; ".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
