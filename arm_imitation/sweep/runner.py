"""Run many independent tasks on Ray: a local Ray on this machine by default, or an existing cluster.

Each :class:`Task` becomes one Ray task with ``num_cpus=1`` that runs with one BLAS/torch thread, so
N workers use N cores and nothing oversubscribes. A task that raises is retried up to
``retries`` times and then reported with its traceback; a task whose worker process dies is
resubmitted by Ray (``max_retries``) the same number of times. One task's failure never costs the
others their results. Every finished task is handed to ``on_outcome`` at once (the caller stores
it), so an interrupted sweep keeps what finished; Ctrl-C cancels what is still queued or running
and re-raises ``KeyboardInterrupt``.

``backend="inline"`` runs the same tasks one after another in this process (no Ray): the serial
path, for debugging and for checking that Ray changes no number.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from arm_imitation.errors import ConfigError

BACKENDS = ("ray", "inline")
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


@dataclass(frozen=True)
class RunnerConfig:
    """workers: CPUs of the local Ray (default: every core; ignored for a cluster); address: an
    existing Ray cluster ("host:port", default the RAY_ADDRESS variable, else a local Ray);
    retries: extra attempts per task; backend: "ray" | "inline"; progress: a progress bar."""

    workers: int | None = None
    address: str | None = None
    retries: int = 2
    backend: str = "ray"
    progress: bool = True
    desc: str = "sweep"

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"unknown backend {self.backend!r}; valid: {list(BACKENDS)}")
        if (self.workers is not None and self.workers < 1) or self.retries < 0:
            raise ConfigError(f"need workers >= 1 and retries >= 0, got {self.workers}, {self.retries}")

    def cluster_address(self) -> str | None:
        return self.address or os.environ.get("RAY_ADDRESS") or None


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(*args)`` (a module-level, picklable function); ``key`` identifies it."""

    key: str
    fn: Callable
    args: tuple = ()
    label: str = ""


@dataclass
class Outcome:
    """What became of a task: ``ok`` with ``value``, or ``error`` (the traceback text) after ``attempts``."""

    task: Task
    ok: bool
    value: Any = None
    error: str | None = None
    attempts: int = 1
    seconds: float = 0.0
    node: str = field(default="")


def _one_thread() -> None:
    """One BLAS/OpenMP thread: through the environment for libraries not loaded yet (torch reads it at
    import), and for torch directly when the process has already loaded it."""
    for k, v in THREAD_ENV.items():
        os.environ.setdefault(k, v)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def call(fn: Callable, args: tuple) -> tuple[bool, Any, float, str]:
    """Run ``fn(*args)`` with one thread: (ok, value or traceback text, seconds, host)."""
    import platform

    _one_thread()
    t0 = time.perf_counter()
    try:
        value, ok = fn(*args), True
    except Exception:  # reported to the driver as text; the task's failure must not stop the sweep
        value, ok = traceback.format_exc(), False
    return ok, value, time.perf_counter() - t0, platform.node()


def run(tasks: Sequence[Task], cfg: RunnerConfig, on_outcome: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Run ``tasks``; returns their outcomes in task order (``on_outcome`` gets each as it finishes)."""
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise ConfigError("task keys must be unique")
    if not tasks:
        return []
    runner = _inline if cfg.backend == "inline" else _ray
    done: dict[str, Outcome] = {}
    with _Progress(len(tasks), cfg) as bar:

        def report(o: Outcome) -> None:
            done[o.task.key] = o
            bar.update(o)
            if on_outcome is not None:
                on_outcome(o)

        runner(tasks, cfg, report)
    return [done[k] for k in keys]


def _inline(tasks: Sequence[Task], cfg: RunnerConfig, report: Callable[[Outcome], None]) -> None:
    for task in tasks:
        for attempt in range(1, cfg.retries + 2):
            ok, value, seconds, node = call(task.fn, task.args)
            if ok or attempt == cfg.retries + 1:
                break
        report(Outcome(task, ok, value if ok else None, None if ok else value, attempt, seconds, node))


def _cpus() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def connect(cfg: RunnerConfig):
    """The ``ray`` module, initialised per ``cfg`` unless Ray is already running in this process.

    Workers hold every numeric library to one thread (tasks ask for ``num_cpus=1``); Ray's usage
    statistics are off.
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray

    if ray.is_initialized():
        return ray
    env = {"env_vars": {**THREAD_ENV, "RAY_USAGE_STATS_ENABLED": "0"}}
    address = cfg.cluster_address()
    if address:
        ray.init(address=address, runtime_env=env, log_to_driver=False)
    else:
        ray.init(num_cpus=cfg.workers or _cpus(), include_dashboard=False, runtime_env=env, log_to_driver=False)
    return ray


def _ray(tasks: Sequence[Task], cfg: RunnerConfig, report: Callable[[Outcome], None]) -> None:
    ray = connect(cfg)
    remote = ray.remote(num_cpus=1, max_retries=cfg.retries)(call)
    pending = {remote.remote(t.fn, t.args): (t, 1) for t in tasks}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in ready:
                task, attempt = pending.pop(ref)
                try:
                    ok, value, seconds, node = ray.get(ref)
                except ray.exceptions.RayError as exc:  # the worker died more often than retries allow
                    ok, value, seconds, node = False, f"{type(exc).__name__}: {exc}", 0.0, ""
                    attempt = cfg.retries + 1
                if not ok and attempt <= cfg.retries:
                    pending[remote.remote(task.fn, task.args)] = (task, attempt + 1)
                    continue
                report(Outcome(task, ok, value if ok else None, None if ok else value, attempt, seconds, node))
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise


class _Progress:
    """tqdm bar over tasks with done / failed counts and the ETA."""

    def __init__(self, total: int, cfg: RunnerConfig) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="job", desc=cfg.desc, disable=not cfg.progress, dynamic_ncols=True)
        self.ok = self.failed = 0

    def update(self, o: Outcome) -> None:
        self.ok += o.ok
        self.failed += not o.ok
        self.bar.set_postfix({"done": self.ok, "failed": self.failed, "left": self.bar.total - self.ok - self.failed})
        self.bar.update(1)

    def __enter__(self) -> _Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.bar.close()
