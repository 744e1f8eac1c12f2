"""Record demonstrations: plan every (shape, demo) first, then simulate and write them (sweep tasks).

``record(cfg, shapes, demos, out)`` is what ``record-demos`` runs. Each shape folder carries a
recording manifest (:mod:`arm_imitation.data.manifest`): marked "recording" before the first file
is written and "complete" after the last, when the episode files of the recorded demos that this
recording did not write, and that an earlier recording did, are removed as stale. Files the
recordings did not write are never replaced or removed; a recording that fails or is interrupted
leaves its folders marked incomplete, which training refuses. A recording task whose driver (the
process that called :func:`record`) has died writes nothing more: with Ray the workers outlive a
killed driver, so each task checks, before each file, that the driver is still there.
"""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass, field
from pathlib import Path

from arm_imitation.data import manifest
from arm_imitation.data.recorder import DemoRecorder, EpisodeStats, episode_file, plan_demo
from arm_imitation.data.settings import RecordConfig
from arm_imitation.errors import SimulationError, TorqueSaturationError
from arm_imitation.sweep.runner import RunnerConfig, Task, run
from arm_imitation.sweep.store import job_key
from arm_imitation.task.lasa import SHAPES


@dataclass
class Recording:
    """rows: stats of every written file (shape, demo, clean first); removed: stale files removed."""

    rows: list[EpisodeStats] = field(default_factory=list)
    removed: list[Path] = field(default_factory=list)


def driver_alive(driver: tuple[str, int]) -> bool:
    """False once the process ``driver`` = (host name, pid) is gone (always True from another host)."""
    host, pid = driver
    if host != socket.gethostname():
        return True
    try:
        os.kill(pid, 0)
        with open(f"/proc/{pid}/stat", "rb") as fh:  # a killed process not yet reaped is a zombie
            return fh.read().rsplit(b")", 1)[-1].split()[0] != b"Z"
    except ProcessLookupError:
        return False
    except OSError:  # no /proc (not Linux) or not ours to signal: it exists
        return True


def record_demo(
    cfg: RecordConfig, xml: str, shape: str, k: int, out: str, driver: tuple[str, int] | None = None
) -> list[EpisodeStats]:
    """Simulate and write every episode of demo ``k`` of ``shape`` (one sweep task); nothing more is
    written once ``driver`` (host name, pid) has died."""
    stop = None if driver is None else (lambda: not driver_alive(driver))
    return DemoRecorder(cfg, xml).record(shape, k, Path(out), stop)


def record(
    cfg: RecordConfig,
    shapes: list[str],
    demos: list[int],
    out: Path,
    workers: int = 1,
    progress: bool = True,
    address: str | None = None,
) -> Recording:
    """Check every (shape, demo), then record them (in this process for one worker and no cluster,
    else as Ray tasks on a local Ray with ``workers`` CPUs or on the cluster at ``address``); see the
    module docstring for the manifests. SimulationError if any demo failed (the others are still
    written; the folders stay marked incomplete)."""
    plans = {(s, k): plan_demo(cfg, s, k) for s in shapes for k in demos}  # fails before writing
    for s in shapes:
        planned = [episode_file(out, s, k, tag).name for k in demos for tag in cfg.augment.tags()]
        manifest.begin(Path(out) / s, s, planned, demos)
    order = sorted(plans, key=lambda sk: -len(plans[sk].path_ref))  # longest first balances workers
    xml = DemoRecorder(cfg).plant.xml
    driver = (socket.gethostname(), os.getpid())
    tasks = [Task(job_key([s, k]), record_demo, (cfg, xml, s, k, str(out), driver), f"{s} demo {k}") for s, k in order]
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
    done = Recording(sorted(rows, key=lambda r: (SHAPES.index(r.shape), r.demo_index, r.tag != "clean", r.tag)))
    for s in shapes:
        written = [Path(r.file).name for r in done.rows if r.shape == s]
        done.removed += manifest.finish(Path(out) / s, written, demos)
    return done


def _failure(text: str, labels: list[str]) -> Exception:
    """The error of a failed recording task (its traceback text ends with the exception's line)."""
    last = text.strip().splitlines()[-1]
    cls = TorqueSaturationError if last.startswith("arm_imitation.errors.TorqueSaturationError") else SimulationError
    return cls(f"recording failed for {', '.join(labels)}: {last}")
