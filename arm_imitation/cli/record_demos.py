"""`record-demos`: track LASA shapes with the MuJoCo arm's computed-torque expert, write MCAP files.

Output: ``<out>/<Shape>/demo_<k>.mcap`` (clean) and ``demo_<k>_<tag><j>.mcap`` (excitation episodes,
see :mod:`arm_imitation.data.augment`), and ``<out>/<Shape>/.recording.json``, the manifest of what
the recording wrote and whether it completed (:mod:`arm_imitation.data.manifest`); with ``--rrd
PATH`` also a Rerun recording of the clean demos (the arm, the reference and the measured
end-effector paths, torques and joints; ``--view`` opens it in a desktop viewer where one can
start). Every demo and start is checked for reachability, and --out for writability, before any
simulation, so a bad mapping or folder writes nothing. Exit codes: 0 ok, 1 simulation/saturation
failure, 2 bad input (unknown shape, unreachable mapping, invalid option, unusable --out, files in
the way that the recordings did not write), 130 interrupted (the folder stays marked incomplete).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict
from pathlib import Path

from arm_imitation.cli.common import run_command
from arm_imitation.cli.options import CONFIG_HELP, HelpFormatter, add_settings, config_file, merged_settings
from arm_imitation.data.settings import RecordSettings
from arm_imitation.errors import ConfigError, SimulationError, TorqueSaturationError
from arm_imitation.paths import check_output_dir, check_replaceable_json
from arm_imitation.task.lasa import N_DEMOS, SHAPES, check_shape_name

SUMMARY_KEYS = ("wall_time_s", "config", "shapes", "episodes", "argv")
"""What a --summary-json file holds (an existing file without them is not replaced)."""


def build_parser() -> argparse.ArgumentParser:
    """All options of `record-demos` (cli.py only delegates to :func:`main`)."""
    p = argparse.ArgumentParser(
        prog="record-demos",
        description=__doc__.split("\n\n")[0],
        formatter_class=HelpFormatter,
    )
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--shape", action="append", metavar="NAME", help="LASA shape (repeatable)")
    which.add_argument("--all", action="store_true", help=f"all {len(SHAPES)} shapes")
    p.add_argument("--demo", action="append", type=int, metavar="K", help="demo index 0..6 (repeatable; default: all)")
    p.add_argument("--out", type=Path, default=Path("demos"), help="output folder")
    p.add_argument("--config", type=Path, metavar="FILE", help=CONFIG_HELP)
    add_settings(p.add_argument_group("recording"), RecordSettings)
    p.add_argument(
        "--workers", type=int, default=1, help="demos recorded at once (more than 1: Ray tasks on a local Ray)"
    )
    p.add_argument("--address", help="record on an existing Ray cluster (host:port; default RAY_ADDRESS)")
    p.add_argument("--summary-json", type=Path, metavar="PATH", help="also write the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    view = p.add_argument_group("viewing")
    view.add_argument("--rrd", type=Path, metavar="PATH", help="also write the clean demos as a Rerun recording")
    view.add_argument("--view", action="store_true", help="with --rrd: also open a desktop Rerun viewer")
    return p


def config_from_args(args: argparse.Namespace):
    """Validated RecordConfig of the defaults, the --config file and the options given (ConfigError)."""
    return merged_settings(RecordSettings, args, config_file(args)).record_config()


def _selection(args: argparse.Namespace) -> tuple[list[str], list[int]]:
    shapes = list(SHAPES) if args.all else [check_shape_name(s) for s in dict.fromkeys(args.shape)]
    demos = sorted(set(args.demo)) if args.demo else list(range(N_DEMOS))
    bad = [k for k in demos if not 0 <= k < N_DEMOS]
    if bad:
        raise ConfigError(f"demo indices must be in 0..{N_DEMOS - 1}, got {bad}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.view and args.rrd is None:
        raise ConfigError("--view needs --rrd PATH (the recording it shows)")
    return shapes, demos


def _record(args: argparse.Namespace) -> int:
    from arm_imitation.atomic import atomic_write_json
    from arm_imitation.data.recording import record
    from arm_imitation.data.summary import format_table, summarize, worst_clean

    cfg = config_from_args(args)
    shapes, demos = _selection(args)
    check_output_dir(args.out)
    if args.summary_json:
        check_replaceable_json(args.summary_json, SUMMARY_KEYS, "--summary-json")
        check_output_dir(args.summary_json.parent, "--summary-json")
    start = time.perf_counter()
    done = record(cfg, shapes, demos, args.out, args.workers, not args.no_progress, args.address)
    wall = time.perf_counter() - start
    rows, stale = done.rows, done.removed
    table = summarize(rows)
    print(format_table(table, cfg.arm.torque_limits))
    w = worst_clean(rows)
    print(
        f"\n{len(rows)} files in {args.out} ({len(stale)} stale removed), wall {wall:.1f} s; worst "
        f"tracking {w.shape} demo {w.demo_index}: {1e3 * w.rms_error:.3f} mm RMS"
    )
    if args.summary_json:
        summary = {
            "wall_time_s": wall,
            "config": asdict(cfg),
            "shapes": table,
            "episodes": [asdict(r) for r in rows],
            "argv": sys.argv[1:],
        }
        atomic_write_json(args.summary_json, summary)
    if args.rrd is not None:
        print(
            f"recording {_write_rrd(args, [r.file for r in rows if r.tag == 'clean'])} (open with `rerun {args.rrd}`)"
        )
    return 0


def _write_rrd(args: argparse.Namespace, files: list[str]) -> Path:
    """The clean demos just written, read back, as one Rerun recording at --rrd."""
    from arm_imitation.data.reader import read_demo
    from arm_imitation.viz.demos import log_demos
    from arm_imitation.viz.sinks import RerunConfig

    config = RerunConfig(mode="spawn" if args.view else "save", path=args.rrd, application_id="arm_imitation_demos")
    return log_demos((read_demo(f) for f in files), config)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `record-demos`; returns the process exit code."""
    failures = (((SimulationError, TorqueSaturationError), "simulation failed"),)
    return run_command(build_parser(), argv, _record, failures=failures)


if __name__ == "__main__":
    sys.exit(main())
