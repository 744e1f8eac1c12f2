"""`train-policy`: fit M2 (coupling or linear α) or behavioural cloning from recorded MCAP demos.

Writes to --out (default runs/<shape>_<method>[_<alpha>]_s<seed>): policy.safetensors, config.json,
metrics.json, certificate.json (M2), settings.json (every setting of the run: ``--config`` it to
train it again), loss.png, and resume.safetensors/resume.json, committed as one set under a lock.
Exit codes: 0 done (converged or budget spent), 130 interrupted (Ctrl-C / SIGTERM; resumable with
--resume), 2 bad input or configuration (also an unusable or locked --out), 1 training failure
(non-finite loss, divergence, or no parameter change: nothing is written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from arm_imitation.cli.common import run_command
from arm_imitation.cli.options import CONFIG_HELP, HelpFormatter, add_settings, config_file, merged_settings
from arm_imitation.errors import ConfigError, TrainingDivergedError
from arm_imitation.learn.config import TrainSettings
from arm_imitation.learn.policies import PRESETS, preset
from arm_imitation.paths import check_path
from arm_imitation.task.lasa import check_shape_name


def build_parser() -> argparse.ArgumentParser:
    """All options of `train-policy` (the training options come from TrainSettings)."""
    p = argparse.ArgumentParser(
        prog="train-policy", description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter
    )
    p.add_argument("--config", type=Path, metavar="FILE", help=CONFIG_HELP)
    p.add_argument(
        "--preset",
        choices=list(PRESETS),
        help="start from a named method of the policy registry (its method, α and recipe options); "
        "--config and the options given override it",
    )
    p.add_argument(
        "--demos", type=Path, help="DIR/<Shape> with demo_*.mcap, or DIR with --shape (or demo_dir in --config)"
    )
    p.add_argument("--shape", help="shape folder inside --demos (a LASA shape name)")
    add_settings(p, TrainSettings)
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run in --out")
    p.add_argument("--stop-after", type=int, help=argparse.SUPPRESS)  # test hook: behave as interrupted
    return p


def settings_from_args(args: argparse.Namespace) -> TrainSettings:
    """TrainSettings of the defaults, the --config file and the options given, in that order."""
    values = {**(preset(args.preset) if args.preset else {}), **config_file(args)}
    if args.demos is not None:
        demos = check_path(args.demos, "--demos")
        values["demo_dir"] = str(demos / check_shape_name(args.shape) if args.shape else demos)
    elif args.shape:
        raise ConfigError("--shape needs --demos DIR")
    if "demo_dir" not in values:
        raise ConfigError("the demos are missing: pass --demos DIR (or demo_dir in --config)")
    if args.stop_after is not None:
        values["stop_after"] = args.stop_after
    return merged_settings(TrainSettings, args, values)


def _train(args: argparse.Namespace) -> int:
    from arm_imitation.learn.training import EXIT_INTERRUPTED, train

    code, metrics = train(settings_from_args(args), resume=args.resume, overwrite=args.overwrite)
    held = metrics["imitation"]["heldout"]["all"]
    print(
        f"train-policy: {metrics['status']} after {metrics['iterations']} iterations in "
        f"{metrics['wall_time_s']:.1f} s ({metrics['ms_per_iter']:.2f} ms/it); held-out torque RMSE "
        f"{held['rmse_nm']:.4g} N·m (NSE {held['nse']:.3g})"
    )
    if code == EXIT_INTERRUPTED:
        print("train-policy: interrupted; continue with the same options plus --resume", file=sys.stderr)
    return code


def main(argv: list[str] | None = None) -> int:
    """Entry point of `train-policy`; returns the process exit code."""
    failures = (((FloatingPointError, TrainingDivergedError), "training failed"),)
    return run_command(build_parser(), argv, _train, failures=failures)


if __name__ == "__main__":
    sys.exit(main())
