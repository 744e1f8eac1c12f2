"""Benchmark the two fits of the certificate weight Q at the training's sizes: the Adam fit (default)
and the convex program (``--lyapunov-solver lp``), as seconds per fit and their ratio.

A synthetic case of the training's shape: a Schur closed loop A (N × N, N = 20), a 'plant' that
steps with A plus a fixed random perturbation, ``--rollouts`` rollouts of ``--length`` states from
random starts and ``--tube`` single steps. Both fits see the same sets, as in
``learn/lyapunov_fit.py``.

    python tools/bench_lyapunov_fit.py [--rollouts 25] [--length 130] [--tube 1024] [--repeats 3]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from timing import best_per_call


def synthetic_case(rng, N: int, n_rollouts: int, length: int, n_tube: int):
    """(A (N, N) Schur, rollouts [(z (length, N), keep)], tube (z0, z1) (n_tube, N) each)."""
    A = rng.normal(size=(N, N))
    A *= 0.97 / max(abs(np.linalg.eigvals(A)))
    F = A + 0.03 * rng.normal(size=(N, N)) / np.sqrt(N)
    rollouts = []
    for _ in range(n_rollouts):
        z = [rng.normal(size=N)]
        for _ in range(length - 1):
            z.append(F @ z[-1])
        rollouts.append((np.array(z), np.ones(length - 1, bool)))
    z0 = rng.normal(size=(n_tube, N))
    return A, rollouts, (z0, z0 @ F.T)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rollouts", type=int, default=25)
    p.add_argument("--length", type=int, default=130)
    p.add_argument("--tube", type=int, default=1024)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    from arm_imitation.koopman.converse import lyapunov_P
    from arm_imitation.koopman.lyapunov_lp import fit_weight_lp
    from arm_imitation.koopman.lyapunov_weight import fit_weight
    from arm_imitation.learn.lyapunov_fit import rollout_pairs

    A, rollouts, tube = synthetic_case(np.random.default_rng(0), 20, args.rollouts, args.length, args.tube)
    pairs = rollout_pairs(rollouts)
    Q = fit_weight(A, [tube, pairs])
    adam = best_per_call(lambda: fit_weight(A, [tube, pairs]), 1, args.repeats)
    lp = best_per_call(lambda: fit_weight_lp(A, rollouts, [tube], lyapunov_P(A, Q)), 1, args.repeats)
    print(f"{args.rollouts} rollouts x {args.length} states, {args.tube} tube steps, N = 20")
    print(f"adam fit: {adam:.2f} s; lp fit (from it): {lp:.2f} s; lp / adam = {lp / adam:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
