"""Benchmark of the sweep runner: one 16-job closed-loop grid with 1 and with 2 Ray workers, and the
per-task overhead that Ray adds (no-op tasks through Ray vs in this process).

    .venv/bin/python tools/bench_sweep.py [--max-iters 300] [--work DIR]

The grid: Angle and Sine × both arm variants × M2-coupling and BC × seeds 0 and 1, demo 6 held out,
`--max-iters` Adam iterations, the default scenarios. Demos are recorded first (not timed); each
run trains into a fresh work folder, so both runs do the same work. Prints wall times, the
speed-up (1-worker time / 2-worker time), whether both runs gave identical records, and the
overhead per task. Run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from arm_imitation.paper.closed_loop.study import StudyConfig, jobs, parse_method, record_shape, run_job, untimed
from arm_imitation.sweep.runner import RunnerConfig, Task, connect, run
from arm_imitation.sweep.store import job_key

SHAPES, VARIANTS, METHODS, SEEDS = ("Angle", "Sine"), ("vertical", "table"), ("m2_coupling", "bc"), (0, 1)


def noop(i: int) -> int:
    return i


def grid_run(work: Path, demos: Path, cfg: StudyConfig, workers: int) -> tuple[float, float, list[dict]]:
    """Wall time, summed task time and records of the grid on a local Ray with ``workers`` CPUs
    (fresh runs folder)."""
    shutil.rmtree(work, ignore_errors=True)
    (work / "demos").parent.mkdir(parents=True, exist_ok=True)
    (work / "demos").symlink_to(demos)
    tasks = [Task(job_key([j.shape, j.variant, j.method.label, j.seed]), run_job, (j, work, cfg)) for j in jobs(cfg)]
    import ray

    ray.shutdown()
    connect(RunnerConfig(workers=workers))
    t0 = time.perf_counter()
    outs = run(tasks, RunnerConfig(workers=workers, progress=False))
    wall = time.perf_counter() - t0
    bad = [o.error for o in outs if not o.ok]
    if bad:
        raise RuntimeError(bad[0])
    return wall, sum(o.seconds for o in outs), [untimed(o.value) for o in outs]


def overhead(n: int = 200) -> tuple[float, float]:
    """Seconds per no-op task through Ray (2 workers, already started) and in this process."""
    tasks = [Task(job_key(i), noop, (i,)) for i in range(n)]
    t0 = time.perf_counter()
    run(tasks, RunnerConfig(workers=2, progress=False))
    ray_s = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    run(tasks, RunnerConfig(backend="inline", progress=False))
    return ray_s, (time.perf_counter() - t0) / n


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--max-iters", type=int, default=300, help="Adam iterations per training job")
    p.add_argument("--work", type=Path, help="scratch folder (default: a temporary one, removed at the end)")
    args = p.parse_args(argv)
    root = args.work or Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    cfg = StudyConfig(SHAPES, VARIANTS, tuple(parse_method(m) for m in METHODS), SEEDS, (6,), max_iters=args.max_iters)
    for v in VARIANTS:
        for s in SHAPES:
            record_shape(root / "demos", v, s)
    one, busy1, rec1 = grid_run(root / "w1", root / "demos", cfg, 1)
    two, busy2, rec2 = grid_run(root / "w2", root / "demos", cfg, 2)
    ray_s, inline_s = overhead()
    print(
        f"16-job grid (max_iters {args.max_iters}): 1 worker {one:.1f} s, 2 workers {two:.1f} s, "
        f"speed-up {one / two:.2f}x; identical records: {rec1 == rec2}"
    )
    print(
        f"summed task time: {busy1:.1f} s with 1 worker, {busy2:.1f} s with 2 "
        f"(2-worker busy fraction {busy2 / (2 * two):.2f})"
    )
    print(
        f"per-task overhead: {1e3 * ray_s:.2f} ms through Ray vs {1e3 * inline_s:.3f} ms in process "
        f"(+{1e3 * (ray_s - inline_s):.2f} ms per task)"
    )
    if args.work is None:
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
