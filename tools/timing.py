"""The benchmarks' timer: the best of a few repeats, the one least disturbed by other processes."""

from __future__ import annotations

import time


def best_per_call(fn, reps: int, repeats: int = 5) -> float:
    """Seconds per call of ``fn()``: one warm-up call, then the best of ``repeats`` runs of ``reps`` calls."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t) / reps)
    return best
