"""Benchmark: write_demo / read_demo per file, and our CDR encoder vs mcap_ros2's generic encoder.

Usage: .venv/bin/python tools/bench_mcap_io.py [--steps 120] [--files 50]
Prints milliseconds per file (median of the files). Wall-clock, so noisy on a shared machine.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from arm_imitation.data.demo import ARRAY_FIELDS, REQUIRED_METADATA_KEYS, DemoRecord, time_grid
from arm_imitation.data.schema import JOINT_STATE, schema_text
from arm_imitation.data.writer import encode_topics, read_demo, write_demo


def _record(n_steps: int) -> DemoRecord:
    rng = np.random.default_rng(0)
    meta = {k: 0 for k in REQUIRED_METADATA_KEYS} | {"control_period": 0.05, "joint_names": ["shoulder", "elbow"]}
    arrays = {f: rng.standard_normal((n_steps, 2)) for f in ARRAY_FIELDS}
    return DemoRecord(metadata=meta, t=time_grid(n_steps, 0.05), mjcf_xml="<mujoco/>" * 300, **arrays)


def _median_ms(fn, n: int) -> float:
    times = []
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=120, help="control steps per demo (120 = 6 s at 0.05 s)")
    parser.add_argument("--files", type=int, default=50)
    args = parser.parse_args()
    record = _record(args.steps)
    from mcap_ros2._dynamic import serialize_dynamic  # reference encoder, for comparison only

    encode = serialize_dynamic(JOINT_STATE, schema_text(JOINT_STATE))[JOINT_STATE]
    head = {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}

    def generic(i):
        return [
            encode(
                {
                    "header": head,
                    "name": ["shoulder", "elbow"],
                    "position": record.q[k].tolist(),
                    "velocity": record.qd[k].tolist(),
                    "effort": record.tau[k].tolist(),
                }
            )
            for k in range(args.steps)
        ]

    with tempfile.TemporaryDirectory() as tmp:
        paths = [Path(tmp) / f"demo_{i}.mcap" for i in range(args.files)]
        w = _median_ms(lambda i: write_demo(paths[i], record), args.files)
        r = _median_ms(lambda i: read_demo(paths[i]), args.files)
        size = paths[0].stat().st_size
    ours = _median_ms(lambda i: encode_topics(record), args.files)
    ref = _median_ms(generic, min(args.files, 20))
    print(f"T = {args.steps} steps, {size / 1024:.1f} KiB per file")
    print(f"write_demo (atomic, fsync): {w:.2f} ms/file")
    print(f"read_demo (validated):      {r:.2f} ms/file")
    print(f"encode all 4 topics (ours): {ours:.3f} ms/file; mcap_ros2 generic, /joint_states only: {ref:.2f} ms")


if __name__ == "__main__":
    main()
