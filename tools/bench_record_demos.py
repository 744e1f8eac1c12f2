"""Benchmark `record-demos --all`: wall time (target < 60 s on 2 cores) and the acceptance figures.

Runs the real command in a fresh interpreter (import time included) into a temporary folder,
then reads its JSON summary and a sample of the written files back, and prints:
wall time, file count, worst clean tracking RMS / peak / final error (target < 1 mm), largest
expert torque / limit (target < 1, no saturation).

    .venv/bin/python tools/bench_record_demos.py [--workers 2] [--keep DIR] [-- extra record-demos args]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(out: Path, workers: int, extra: list[str]) -> float:
    cmd = [
        sys.executable,
        "-m",
        "arm_imitation.cli.record_demos",
        "--all",
        "--out",
        str(out),
        "--workers",
        str(workers),
        "--no-progress",
        "--summary-json",
        str(out / "summary.json"),
        *extra,
    ]
    load = os.getloadavg()[0]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"record-demos failed ({proc.returncode}):\n{proc.stderr}")
    print(proc.stdout)
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(
        f"CPU time of the command and its workers: {usage.ru_utime + usage.ru_stime:.1f} s "
        f"(user {usage.ru_utime:.1f}, sys {usage.ru_stime:.1f}); 1-min load average before start "
        f"{load:.2f} on {os.cpu_count()} CPUs (other processes slow the wall time)"
    )
    return wall


def _report(out: Path, wall: float, workers: int) -> bool:
    from arm_imitation.data.writer import read_demo

    summary = json.loads((out / "summary.json").read_text())
    clean = [e for e in summary["episodes"] if e["tag"] == "clean"]
    worst = max(clean, key=lambda e: e["rms_error"])
    peak = max(max(e["peak_ratio"]) for e in summary["episodes"])
    sat = sum(e["saturated_steps"] for e in summary["episodes"])
    final = max(e["final_error"] for e in summary["episodes"] if not e["tag"].startswith("noise"))
    max_err = max(e["max_error"] for e in clean)
    files = sorted(out.glob("*/*.mcap"))
    sample = [read_demo(p) for p in files[:: max(1, len(files) // 20)]]
    print(
        f"record-demos --all, {workers} workers: wall {wall:.1f} s (command {summary['wall_time_s']:.1f} s "
        f"after imports), {len(files)} files, {sum(p.stat().st_size for p in files) / 2**20:.1f} MiB"
    )
    print(
        f"worst clean tracking: {worst['shape']} demo {worst['demo_index']}: RMS "
        f"{1e3 * worst['rms_error']:.3f} mm; worst peak {1e3 * max_err:.3f} mm; "
        f"worst final (non-noise) {1e3 * final:.4f} mm"
    )
    print(f"max |expert torque| / limit {peak:.3f}; saturated steps {sat}; read back {len(sample)} files OK")
    ok = wall < 60 and 1e3 * worst["rms_error"] < 1 and 1e3 * final < 1 and peak < 1 and sat == 0
    print("ACCEPTANCE", "PASS" if ok else "FAIL")
    return ok


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--keep", type=Path, help="record into this folder and keep it")
    p.add_argument("extra", nargs="*", help="extra record-demos arguments (after --)")
    args = p.parse_args()
    if args.keep:
        return 0 if _report(args.keep, _run(args.keep, args.workers, args.extra), args.workers) else 1
    with tempfile.TemporaryDirectory(prefix="bench_record_") as tmp:
        return 0 if _report(Path(tmp), _run(Path(tmp), args.workers, args.extra), args.workers) else 1


if __name__ == "__main__":
    sys.exit(main())
