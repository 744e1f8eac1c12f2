"""Benchmark ``--help`` of the three commands (fresh interpreter each; best of ``--reps``), with the
bare interpreter and ``import numpy`` as the baseline, and list the heavy modules each one imports.

    .venv/bin/python tools/bench_cli_help.py [--reps 5]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

COMMANDS = ("record_demos", "train_policy", "rollout_policy")
HEAVY = ("torch", "mujoco", "dm_control", "scipy", "matplotlib", "rerun", "mcap")


def best_s(code: str, reps: int) -> float:
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        best = min(best, time.perf_counter() - t)
    return best


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reps", type=int, default=5, help="runs per command (the best counts)")
    args = p.parse_args(argv)
    bare, numpy = best_s("pass", args.reps), best_s("import numpy", args.reps)
    print(f"python -c pass: {bare:.3f} s; import numpy: {numpy:.3f} s")
    for name in COMMANDS:
        help_code = f"from arm_imitation.cli.{name} import main; main(['--help'])"
        seconds = best_s(help_code, args.reps)
        probe = f"import sys\n{help_code}\nprint(sorted(k for k in {HEAVY!r} if k in sys.modules))"
        heavy = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True).stdout.splitlines()[-1]
        print(
            f"{name.replace('_', '-'):15s} --help {seconds:.3f} s ({seconds / bare:.1f}x bare python), imports {heavy}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
