"""Reproduce the paper's experiments (Fig. 3, 4(a,b), 4(c) + 5, 6) and write one markdown report.

    tools/reproduce_paper [--out DIR] [--only STEP ...] [--quick] [--force] [--m1-epochs N]

Runs the steps of :mod:`.steps` (each a subprocess into OUT/<step>/); OUT defaults to results/paper
(results/paper_quick with --quick) in the repository. Writes OUT/REPORT.md (the tools' tables, links
to their figures, the exact command lines and wall times) and OUT/<step>/reproduce_log.json.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from arm_imitation.arguments import Accumulate
from arm_imitation.errors import ArmImitationError, ConfigError
from arm_imitation.paper.reproduce.report import write_report
from arm_imitation.paper.reproduce.steps import ROOT, STEPS, _display, plan, run_step


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--out", type=Path, help="output folder (default results/paper, or results/paper_quick with --quick)"
    )
    p.add_argument(
        "--only", nargs="+", action=Accumulate, metavar="STEP", help=f"run only these steps, of {list(STEPS)}"
    )
    p.add_argument("--quick", action="store_true", help="every tool in its quick (smoke) mode")
    p.add_argument("--force", action="store_true", help="rerun commands whose output already exists")
    p.add_argument("--address", help="run the sweeps on this Ray cluster (host:port; default a local Ray)")
    p.add_argument("--m1-epochs", type=int, help="override the training epochs of the M1 steps (fig4ab, fig3)")
    return p.parse_args(argv)


def selected_steps(only: list[str] | None) -> list[str]:
    """Step names in run order; ConfigError listing the valid names for an unknown one."""
    bad = [s for s in only or [] if s not in STEPS]
    if bad:
        raise ConfigError(f"unknown step(s) {bad}; valid steps: {list(STEPS)}")
    return [s for s in STEPS if not only or s in only]


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        names = selected_steps(args.only)
        if args.m1_epochs is not None and args.m1_epochs < 1:
            raise ConfigError(f"--m1-epochs must be >= 1, got {args.m1_epochs}")
    except ArmImitationError as exc:
        print(f"reproduce_paper: error: {exc}", file=sys.stderr)
        return 2
    out = args.out or ROOT / ("results/paper_quick" if args.quick else "results/paper")  # default: in the repo
    out = Path(os.path.abspath(out))
    steps, t0, failed = plan(out, args.quick, args.m1_epochs, args.address), time.perf_counter(), []
    for name in names:
        print(f"[reproduce] step {name}: start", flush=True)
        entries = run_step(steps[name], out, args.force)
        failed += [name] if any(e["status"] == "failed" for e in entries) else []
        print(f"[reproduce] step {name}: {'FAILED' if name in failed else 'finished'}", flush=True)
    words = ["tools/reproduce_paper", *(sys.argv[1:] if argv is None else argv)]
    report = write_report(
        out,
        steps,
        {
            "mode": "quick" if args.quick else "full",
            "command": shlex.join(words),
            "utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "wall_s": time.perf_counter() - t0,
        },
    )
    print(f"[reproduce] wrote {_display(report)}" + (f"; failed steps: {failed}" if failed else ""), flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    os.environ.setdefault("RERUN_TELEMETRY_ENABLED", "false")
    sys.exit(main())
