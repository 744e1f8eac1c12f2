"""The sweep runner on a real local Ray: skip on re-run, failures reported, lost workers retried,
a two-node cluster on this machine gives the same results as a local Ray and as the serial path."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from arm_imitation.errors import ConfigError
from arm_imitation.sweep.runner import RunnerConfig, Task, run
from arm_imitation.sweep.store import Store, job_key, run_resumable, write_table

os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
import ray.cloudpickle  # noqa: E402

ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the task functions below travel by value


def work(n: int, scale: float) -> dict:
    """A small deterministic computation: the first n terms of a series, scaled."""
    return {"n": n, "value": scale * math.fsum(1.0 / (k * k) for k in range(1, 2000 * n)), "pid": os.getpid()}


def fails(n: int) -> dict:
    raise ValueError(f"job {n} is broken")


def dies_once(marker: str, n: int) -> dict:
    """Kill the worker process on the first attempt (no exception, the process just exits)."""
    if not os.path.exists(marker):
        Path(marker).write_text("attempted")
        os._exit(1)
    return work(n, 1.0)


def grid(fn=work) -> list[Task]:
    return [Task(job_key({"n": n, "scale": s}), fn, (n, s), f"n{n}_s{s}") for n in (1, 2, 3) for s in (1.0, 2.0)]


def values(records):
    return [{k: v for k, v in r["value"].items() if k != "pid"} for r in records]


def test_tiny_grid_runs_and_a_rerun_skips_every_finished_job(local_ray, tmp_path):
    cfg = RunnerConfig(workers=2, progress=False)
    store, seen = Store(tmp_path / "jobs"), []
    recs, skipped = run_resumable(grid(), cfg, store, on_record=lambda rs: seen.append(len(rs)))
    assert skipped == 0 and seen == [1, 2, 3, 4, 5, 6] and all(r["status"] == "ok" for r in recs)
    assert [r["value"]["n"] for r in recs] == [1, 1, 2, 2, 3, 3]
    again, skipped = run_resumable(grid(), cfg, store)
    assert skipped == 6 and again == recs
    write_table(tmp_path / "t.parquet", [r["value"] for r in recs])
    assert pq.read_table(tmp_path / "t.parquet").column("n").to_pylist() == [1, 1, 2, 2, 3, 3]


def test_a_stale_job_reruns(local_ray, tmp_path):
    store, cfg = Store(tmp_path / "jobs"), RunnerConfig(workers=2, progress=False)
    run_resumable(grid(), cfg, store)
    changed = [Task(job_key({"n": 1, "scale": 3.0}), work, (1, 3.0), "n1_s3")] + grid()[1:]
    recs, skipped = run_resumable(changed, cfg, store)
    assert skipped == 5 and recs[0]["value"]["value"] == pytest.approx(3 * recs[1]["value"]["value"] / 2)


def test_a_task_that_raises_is_reported_with_its_traceback_and_the_rest_finish(local_ray, tmp_path):
    tasks = grid()[:3] + [Task(job_key("bad"), fails, (7,), "bad")]
    outs = run(tasks, RunnerConfig(workers=2, retries=1, progress=False))
    assert [o.ok for o in outs] == [True, True, True, False]
    assert outs[3].attempts == 2 and "ValueError: job 7 is broken" in outs[3].error and "Traceback" in outs[3].error
    recs, _ = run_resumable(tasks, RunnerConfig(workers=2, retries=0, progress=False), Store(tmp_path / "s"))
    assert recs[3]["status"] == "failed" and Store(tmp_path / "s").finished(tasks[3].key) is None


def test_a_worker_killed_mid_task_is_retried_and_the_sweep_completes(local_ray, tmp_path):
    marker = str(tmp_path / "attempt")
    tasks = [Task(job_key("dies"), dies_once, (marker, 2), "dies")] + grid()[:2]
    outs = run(tasks, RunnerConfig(workers=2, retries=2, progress=False))
    assert all(o.ok for o in outs) and Path(marker).exists()
    assert outs[0].value["value"] == work(2, 1.0)["value"]


def test_inline_backend_gives_the_same_results_and_rejects_bad_settings(local_ray, tmp_path):
    ray_recs, _ = run_resumable(grid(), RunnerConfig(workers=2, progress=False), Store(tmp_path / "a"))
    inline, _ = run_resumable(grid(), RunnerConfig(backend="inline", progress=False), Store(tmp_path / "b"))
    assert values(inline) == values(ray_recs)
    with pytest.raises(ConfigError, match="valid"):
        RunnerConfig(backend="spark")
    with pytest.raises(ConfigError, match="unique"):
        run(grid() + grid()[:1], RunnerConfig(backend="inline", progress=False))


RAY = str(Path(sys.executable).with_name("ray"))


def _ray_cli(*args: str, env: dict, timeout: float = 90) -> None:
    subprocess.run([RAY, *args], env=env, check=True, capture_output=True, timeout=timeout)


def _stop_started(tag: str) -> None:
    """Stop the Ray processes of the cluster this test started (their command lines name its temp dir),
    and only those: ``ray stop`` would also stop the local Ray of this test session."""

    def pids():
        for d in Path("/proc").iterdir():
            if d.name.isdigit() and int(d.name) != os.getpid():
                try:
                    if tag in (d / "cmdline").read_bytes().decode(errors="replace"):
                        yield int(d.name)
                except OSError:
                    continue

    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in list(pids()):
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.time() + 3
        while list(pids()) and time.time() < deadline:
            time.sleep(0.2)


def _two_node_script(address: str, out: Path) -> str:
    return (
        "import json, sys\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "import test_sweep as t\n"
        "from arm_imitation.sweep.runner import RunnerConfig\n"
        "from arm_imitation.sweep.store import Store, run_resumable\n"
        f"recs, _ = run_resumable(t.grid(), RunnerConfig(address={address!r}, progress=False), Store({str(out)!r}))\n"
        "print(json.dumps([r['node'] for r in recs]))\n"
    )


def test_two_node_cluster_on_localhost_gives_the_same_results_as_local(local_ray, tmp_path):
    """`ray start --head` plus a second `ray start --address` on 127.0.0.1, stopped at the end."""
    port = 26379 + os.getpid() % 1000
    temp = Path(tempfile.mkdtemp(prefix="rt", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_ADDRESS": ""}
    head = [
        "start",
        "--head",
        "--node-ip-address=127.0.0.1",
        f"--port={port}",
        "--num-cpus=1",
        "--include-dashboard=false",
        f"--temp-dir={temp}",
        "--disable-usage-stats",
    ]
    t0 = time.perf_counter()
    try:
        _ray_cli(*head, env=env)
        _ray_cli(
            "start",
            f"--address=127.0.0.1:{port}",
            "--node-ip-address=127.0.0.1",
            "--num-cpus=1",
            "--disable-usage-stats",
            env=env,
        )
        code = _two_node_script(f"127.0.0.1:{port}", tmp_path / "jobs")
        subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, timeout=120)
    finally:
        _stop_started(str(temp))
        shutil.rmtree(temp, ignore_errors=True)
    local, _ = run_resumable(grid(), RunnerConfig(workers=2, progress=False), Store(tmp_path / "local"))
    cluster = [Store(tmp_path / "jobs").finished(t.key) for t in grid()]
    assert values(cluster) == values(local) and time.perf_counter() - t0 < 180
