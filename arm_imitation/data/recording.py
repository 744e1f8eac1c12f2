"""Record demonstrations: plan every (shape, demo) first, then simulate and write them, in parallel.

``record(cfg, shapes, demos, out)`` is what ``record-demos`` runs; ``remove_stale`` deletes the
episode files of the recorded demos that this recording did not write.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from pathlib import Path

from tqdm import tqdm

from arm_imitation.data.recorder import DemoRecorder, EpisodeStats, RecordConfig, plan_demo
from arm_imitation.task.lasa import SHAPES


def default_workers() -> int:
    """Processes to record with: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


_RECORDER: DemoRecorder | None = None


def _init_worker(cfg: RecordConfig, xml: str) -> None:
    global _RECORDER
    _RECORDER = DemoRecorder(cfg, xml)


def _task(job: tuple[str, int, str]) -> list[EpisodeStats]:
    shape, k, out = job
    return _RECORDER.record(shape, k, Path(out))


def record(
    cfg: RecordConfig, shapes: list[str], demos: list[int], out: Path, workers: int = 1, progress: bool = True
) -> list[EpisodeStats]:
    """Check every (shape, demo), then record them on ``workers`` processes; stats of every file."""
    plans = {(s, k): plan_demo(cfg, s, k) for s in shapes for k in demos}  # fails before writing
    jobs = sorted(plans, key=lambda sk: -len(plans[sk].path_ref))  # longest first balances workers
    jobs = [(s, k, str(out)) for s, k in jobs]
    recorder = DemoRecorder(cfg)
    rows: list[EpisodeStats] = []
    bar = tqdm(total=len(jobs), unit="demo", desc="record-demos", disable=not progress)
    if workers <= 1 or len(jobs) == 1:
        _init_worker(cfg, recorder.plant.xml)
        for job in jobs:
            rows += _task(job)
            bar.update()
    else:
        ctx = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        with ctx.Pool(min(workers, len(jobs)), _init_worker, (cfg, recorder.plant.xml)) as pool:
            for result in pool.imap_unordered(_task, jobs):
                rows += result
                bar.update()
    bar.close()
    return sorted(rows, key=lambda r: (SHAPES.index(r.shape), r.demo_index, r.tag != "clean", r.tag))


def remove_stale(out: Path, shapes: list[str], demos: list[int], rows: list[EpisodeStats]) -> list[Path]:
    """Delete episode files of the recorded (shape, demo) pairs that this run did not write.

    E.g. ``demo_3_noise1.mcap`` left by an earlier run with more augmentation: a folder mixing runs
    with other settings would be a silently inconsistent dataset. Other demos' files are kept.
    """
    written = {Path(r.file).resolve() for r in rows}
    candidates = [
        p
        for s in shapes
        for k in demos
        for p in sorted([*(out / s).glob(f"demo_{k}.mcap"), *(out / s).glob(f"demo_{k}_*.mcap")])
    ]
    stale = [p for p in candidates if p.resolve() not in written]
    for path in stale:
        path.unlink()
    return stale
