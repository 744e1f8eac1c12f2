"""Record demonstrations: plan every (shape, demo) first, then simulate and write them (sweep tasks).

``record(cfg, shapes, demos, out)`` is what ``record-demos`` runs; ``remove_stale`` deletes the
episode files of the recorded demos that this recording did not write.
"""

from __future__ import annotations

import os
from pathlib import Path

from arm_imitation.data.recorder import DemoRecorder, EpisodeStats, RecordConfig, plan_demo
from arm_imitation.errors import SimulationError, TorqueSaturationError
from arm_imitation.sweep.runner import RunnerConfig, Task, run
from arm_imitation.sweep.store import job_key
from arm_imitation.task.lasa import SHAPES


def record_demo(cfg: RecordConfig, xml: str, shape: str, k: int, out: str) -> list[EpisodeStats]:
    """Simulate and write every episode of demo ``k`` of ``shape`` (one sweep task)."""
    return DemoRecorder(cfg, xml).record(shape, k, Path(out))


def record(
    cfg: RecordConfig,
    shapes: list[str],
    demos: list[int],
    out: Path,
    workers: int = 1,
    progress: bool = True,
    address: str | None = None,
) -> list[EpisodeStats]:
    """Check every (shape, demo), then record them (in this process for one worker and no cluster,
    else as Ray tasks on a local Ray with ``workers`` CPUs or on the cluster at ``address``); stats
    of every file. SimulationError if any demo failed (the others are still written)."""
    plans = {(s, k): plan_demo(cfg, s, k) for s in shapes for k in demos}  # fails before writing
    order = sorted(plans, key=lambda sk: -len(plans[sk].path_ref))  # longest first balances workers
    xml = DemoRecorder(cfg).plant.xml
    tasks = [Task(job_key([s, k]), record_demo, (cfg, xml, s, k, str(out)), f"{s} demo {k}") for s, k in order]
    inline = workers <= 1 and not (address or os.environ.get("RAY_ADDRESS"))
    runner = RunnerConfig(
        workers=workers,
        address=address,
        retries=0,
        backend="inline" if inline else "ray",
        progress=progress,
        desc="record-demos",
    )
    outcomes = run(tasks, runner)
    bad = [o for o in outcomes if not o.ok]
    if bad:
        raise _failure(bad[0].error, [o.task.label for o in bad])
    rows = [row for o in outcomes for row in o.value]
    return sorted(rows, key=lambda r: (SHAPES.index(r.shape), r.demo_index, r.tag != "clean", r.tag))


def _failure(text: str, labels: list[str]) -> Exception:
    """The error of a failed recording task (its traceback text ends with the exception's line)."""
    last = text.strip().splitlines()[-1]
    cls = TorqueSaturationError if last.startswith("arm_imitation.errors.TorqueSaturationError") else SimulationError
    return cls(f"recording failed for {', '.join(labels)}: {last}")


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
