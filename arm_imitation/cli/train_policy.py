"""`train-policy`: fit M2 (coupling or linear α) or behavioural cloning from recorded MCAP demos.

Writes to --out (default runs/<shape>_<method>[_<alpha>]_s<seed>): policy.safetensors, config.json,
metrics.json, certificate.json (M2), and resume.safetensors/resume.json. Exit codes: 0 done
(converged or budget spent), 130 interrupted (Ctrl-C / SIGTERM; resumable with --resume), 2 bad
input or configuration, 1 training failure (non-finite loss).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from arm_imitation import __version__
from arm_imitation.atomic import atomic_write_json
from arm_imitation.errors import ArmImitationError, CheckpointError, ConfigError
from arm_imitation.learn.checkpoint import (
    CONFIG_FILE,
    RESUME_FILE,
    config_mismatches,
    load_resume,
    save_policy,
    save_resume,
)
from arm_imitation.learn.config import TrainSettings, make_run_config, resume_key
from arm_imitation.learn.dataset import STATE_SPACES, DatasetConfig, load_dataset, padded
from arm_imitation.learn.loop import LoopState, StopFlag, interrupt_handlers, restore, run, snapshot
from arm_imitation.learn.metrics import certificate_json, imitation_metrics
from arm_imitation.learn.policies import m2 as methods

EXIT_INTERRUPTED = 130


def _s_max(text: str) -> float | None:
    if text.lower() == "none":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0 or 'none', got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    """All options of `train-policy`."""
    p = argparse.ArgumentParser(
        prog="train-policy",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--demos", type=Path, required=True, help="DIR/<Shape> with demo_*.mcap, or DIR with --shape")
    p.add_argument("--shape", help="shape folder inside --demos")
    p.add_argument("--method", choices=methods.METHODS, default="m2")
    p.add_argument("--alpha", choices=("coupling", "linear"), default="coupling", help="M2 pre-feedback α")
    p.add_argument(
        "--linear-offset",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="linear α: u = u_eq + v (else u = v)",
    )
    p.add_argument(
        "--s-mode",
        choices=("normalized", "free"),
        default="normalized",
        help="coupling α: s(0) = 0 (removes the scale gauge) or free s",
    )
    p.add_argument(
        "--s-max", type=_s_max, default=2.0, help="coupling α: bound |s| <= S_MAX via a scaled tanh ('none': unbounded)"
    )
    p.add_argument("--state", choices=STATE_SPACES, default="joint")
    p.add_argument("--decoder", choices=("learned", "projection"), default="learned")
    for c, default, what in (
        ("c1", 1.0, "J_SE'"),
        ("c2", 1.0, "J_SL"),
        ("c3", 1.0, "α J_RE'"),
        ("c4", 1.0, "torque-space imitation |ũ − α(x̃, Kφ(x̃))|²"),
    ):
        p.add_argument(f"--{c}", type=float, default=default, help=f"weight of {what}")
    p.add_argument("--n-z", type=int, default=20, help="lifted dimension N")
    p.add_argument(
        "--init",
        choices=("ls", "random"),
        default="ls",
        help="M2 start: least-squares (A, B, K) for the initial φ, or the random parameters",
    )
    p.add_argument(
        "--holdout",
        type=int,
        action="append",
        metavar="K",
        help="demo index kept out of training (repeatable; default: the highest index)",
    )
    p.add_argument(
        "--max-iters",
        "--epochs",
        dest="max_iters",
        type=int,
        default=TrainSettings.max_iters,
        help="full-batch Adam iterations",
    )
    p.add_argument("--lr", type=float, default=TrainSettings.lr)
    p.add_argument(
        "--patience",
        type=int,
        default=TrainSettings.patience,
        help="early stop after this many non-improving iterations (0: never)",
    )
    p.add_argument(
        "--min-delta",
        type=float,
        default=TrainSettings.min_delta,
        help="relative improvement of the best loss that resets patience",
    )
    p.add_argument("--warmup", type=int, default=TrainSettings.warmup, help="iterations of linear lr warm-up")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads (bitwise determinism needs the same value)")
    p.add_argument("--out", type=Path, help="run directory (default runs/<shape>_<method>[_<alpha>]_s<seed>)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run in --out")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument("--stop-after", type=int, help=argparse.SUPPRESS)  # test hook: behave as interrupted
    return p


def settings_from_args(args: argparse.Namespace) -> TrainSettings:
    demo_dir = args.demos / args.shape if args.shape else args.demos
    return TrainSettings(
        demo_dir=demo_dir,
        method=args.method,
        alpha=args.alpha,
        linear_offset=args.linear_offset,
        s_mode=args.s_mode,
        s_max=args.s_max,
        state=args.state,
        decoder=args.decoder,
        c=(args.c1, args.c2, args.c3, args.c4),
        n_z=args.n_z,
        init=args.init,
        holdout=tuple(args.holdout) if args.holdout else None,
        max_iters=args.max_iters,
        lr=args.lr,
        patience=args.patience,
        min_delta=args.min_delta,
        warmup=args.warmup,
        seed=args.seed,
        threads=args.threads,
        out=args.out,
        progress=not args.no_progress,
        stop_after=args.stop_after,
    )


def _prepare_out(out: Path, resume: bool, overwrite: bool) -> None:
    existing = (out / CONFIG_FILE).exists() or (out / RESUME_FILE).exists()
    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    if resume and not (out / RESUME_FILE).exists():
        raise ConfigError(f"--resume: no resumable run in {out} (missing {RESUME_FILE})")
    if existing and not (resume or overwrite):
        raise ConfigError(f"{out} already holds a run; pass --resume to continue it or --overwrite to replace it")
    out.mkdir(parents=True, exist_ok=True)


def _write_outputs(out: Path, config: dict, model, data, state: LoopState, timing: dict) -> dict:
    """policy + config (+ certificate), then metrics scored through the saved, reloaded policy."""
    from arm_imitation.learn.deploy import load_policy

    tensors = {k: v.detach() for k, v in model.state_dict().items()}
    save_policy(out, tensors, config)
    if config["method"] == "m2":
        atomic_write_json(out / "certificate.json", certificate_json(model))
    else:
        (out / "certificate.json").unlink(missing_ok=True)  # stale, from an overwritten M2 run
    policy = load_policy(out)
    metrics = {
        "status": state.status,
        "iterations": state.step,
        "wall_time_s": state.elapsed_s,
        "cpu_time_s": state.cpu_s,
        "cpu_ms_per_iter": 1e3 * state.cpu_s / max(state.step, 1),
        "ms_per_iter": 1e3 * state.elapsed_s / max(state.step, 1),
        **timing,
        "final_loss": state.history[-1] if state.history else None,
        "loss_history": state.history,
        "imitation": imitation_metrics(policy, data),
        "version": __version__,
    }
    atomic_write_json(out / "metrics.json", metrics)
    return metrics


def train(
    settings: TrainSettings, resume: bool = False, overwrite: bool = False, flag: StopFlag | None = None
) -> tuple[int, dict]:
    """Train per ``settings``; returns (exit code, metrics). Raises ArmImitationError on bad input."""
    t0 = time.perf_counter()
    torch.set_num_threads(settings.threads)
    data = load_dataset(settings.demo_dir, DatasetConfig(state=settings.state, holdout=settings.holdout))
    out = settings.out or Path("runs") / settings.default_name(data.plant.shape)
    _prepare_out(out, resume, overwrite)
    config = make_run_config(settings, data)
    torch.manual_seed(settings.seed)
    model = methods.build(config)
    opt = torch.optim.Adam(model.parameters(), lr=settings.lr)
    state = LoopState()
    if resume:
        saved, tensors = load_resume(out)
        bad = config_mismatches(saved["config"], resume_key(config))
        if bad:
            raise CheckpointError(
                f"cannot resume {out}: the run was started with other settings or data: " + "; ".join(bad)
            )
        restore(model, opt, tensors, saved["optimizer"])
        state = LoopState.from_dict(saved["loop"])
    batch = methods.expand(padded(data.train_episodes, data.norm), config["model"]["n_models"])
    if not resume and settings.init == "ls":
        methods.init_from_data(model, settings.method, batch)
    t_setup = time.perf_counter() - t0
    with interrupt_handlers(flag or StopFlag()) as stop:
        state = run(model, opt, methods.loss_fn(model, settings.method, batch), state, settings.loop_config(), stop)
    tensors, opt_meta = snapshot(model, opt)
    save_resume(out, tensors, {"config": resume_key(config), "optimizer": opt_meta, "loop": state.to_dict()})
    metrics = _write_outputs(out, config, model, data, state, {"setup_s": t_setup, "threads": settings.threads})
    return (EXIT_INTERRUPTED if state.status == "interrupted" else 0), metrics


def main(argv: list[str] | None = None) -> int:
    """Entry point of `train-policy`; returns the process exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help or a usage error (argparse lists the valid choices)
        return int(exc.code or 0)
    try:
        code, metrics = train(settings_from_args(args), resume=args.resume, overwrite=args.overwrite)
    except ArmImitationError as exc:
        print(f"train-policy: error: {exc}", file=sys.stderr)
        return 2
    except FloatingPointError as exc:
        print(f"train-policy: training failed: {exc}", file=sys.stderr)
        return 1
    held = metrics["imitation"]["heldout"]["all"]
    print(
        f"train-policy: {metrics['status']} after {metrics['iterations']} iterations in "
        f"{metrics['wall_time_s']:.1f} s ({metrics['ms_per_iter']:.2f} ms/it); held-out torque RMSE "
        f"{held['rmse_nm']:.4g} N·m (NSE {held['nse']:.3g})"
    )
    if code == EXIT_INTERRUPTED:
        print("train-policy: interrupted; continue with the same options plus --resume", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
