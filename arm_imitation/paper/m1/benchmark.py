"""M1 (SKEL) on LASA, exactly the docs/method.md protocol: shapes × leave-one-out folds, batched training.

    python tools/lasa_m1_benchmark.py [--shape NAME ...] [--set single|multi|all] [--multi]
        [--fold K ...] [--method skel] [--quick] [--epochs N] [--seed S] [--workers 2] [--threads 1]
        [--option KEY=VALUE ...] --out DIR

Defaults: the 26 single shapes × 7 folds = 182 fits. Writes (atomically) into DIR:
  results.json   list, one record per fit: shape, fold (held-out demo 0-6), set, nse, pos_rmse_mm,
                 spectral_radius, train_nse, train_seconds (= the fit's batch training wall time /
                 fits in that batch), seed, epochs, batch, ...
  summary.json   aggregates per set (single / multi): median/mean/max NSE, count NSE > 1, position
                 RMSE, per-shape median + IQR; config; total wall and CPU seconds (workers
                 included), fits per minute
  summary.md     the same as tables (with the authors' reference figures)
  boxplot_nse.png     Fig. 4(a) test and (b) training NSE
  trajectories.png    Fig. 3-style rollouts (held-out demo + perturbed starts) for a few shapes
Timings are wall clock on possibly shared cores: noisy.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch

from arm_imitation.arguments import Accumulate
from arm_imitation.atomic import atomic_write_bytes, atomic_write_json
from arm_imitation.errors import ArmImitationError, ConfigError
from arm_imitation.paper.m1 import protocol
from arm_imitation.paper.m1 import runner as mb
from arm_imitation.paper.m1 import skel as ml
from arm_imitation.paper.m1.methods import METHODS, get_method
from arm_imitation.task import lasa

SETS = {"single": lasa.SINGLE_SHAPES, "multi": lasa.MULTI_SHAPES, "all": lasa.SHAPES}
QUICK = {"single": ("Angle", "Sine"), "multi": ("Multi_Models_1",), "all": ("Angle", "Multi_Models_1")}
QUICK_FOLDS, QUICK_EPOCHS = (0, 3), 60
REFERENCE = (
    "authors' released SKEL models (docs/method.md): median 0.0625, mean 0.110, 1/182 > 1 (max 1.12), pos RMSE 5.7 mm"
)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--shape", nargs="+", action=Accumulate, help="shape names (overrides --set); any of the 30 LASA shapes"
    )
    p.add_argument("--set", choices=sorted(SETS), default="single", help="shape set (default: the 26 single shapes)")
    p.add_argument("--multi", action="store_true", help="same as --set multi (the 4 Multi_Models shapes)")
    p.add_argument("--fold", type=int, nargs="+", action=Accumulate, help="held-out demo indices 0-6 (default: all 7)")
    p.add_argument("--method", default="skel", help=f"one of {sorted(METHODS)}")
    p.add_argument(
        "--quick", action="store_true", help=f"CI smoke: 2 shapes, folds {QUICK_FOLDS}, {QUICK_EPOCHS} epochs"
    )
    p.add_argument("--epochs", type=int, help=f"Adam epochs (default {ml.SkelConfig.epochs})")
    p.add_argument("--lr", type=float, help=f"initial learning rate (default {ml.SkelConfig.lr})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=23, help="most fits per batched model (default 23: 8 batches)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads per process (default 1)")
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="batches trained concurrently as Ray tasks on a local Ray (default 2: one per core; 1: in this "
        "process, no Ray)",
    )
    p.add_argument("--address", help="run the batches on an existing Ray cluster (host:port; default RAY_ADDRESS)")
    p.add_argument(
        "--option",
        nargs="+",
        action=Accumulate,
        default=[],
        metavar="KEY=VALUE",
        help="override any field of the method's config, e.g. warmup_epochs=20 feature_init_scale=3",
    )
    p.add_argument(
        "--plot-shapes", nargs="*", action=Accumulate, help="shapes for trajectories.png (default: up to 6 of the run)"
    )
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    return p.parse_args(argv)


def selection(args) -> tuple[list[str], list[int], int]:
    """(shapes, folds, epochs) after --quick / --set / --multi defaults; validates names and folds."""
    set_name = "multi" if args.multi else args.set
    shapes = args.shape or list(QUICK[set_name] if args.quick else SETS[set_name])
    for s in shapes:
        lasa.check_shape_name(s)
    folds = args.fold if args.fold is not None else list(QUICK_FOLDS if args.quick else protocol.FOLDS)
    for k in folds:
        if k not in protocol.FOLDS:
            raise ConfigError(f"--fold must be in {list(protocol.FOLDS)}, got {k}")
    for s in args.plot_shapes or []:
        if s not in shapes:
            raise ConfigError(f"--plot-shapes {s!r} is not in this run; run shapes: {shapes}")
    epochs = args.epochs if args.epochs is not None else (QUICK_EPOCHS if args.quick else ml.SkelConfig.epochs)
    return list(dict.fromkeys(shapes)), list(dict.fromkeys(folds)), epochs


def parse_options(config_cls, items: list[str]) -> dict:
    """{"key": value} from KEY=VALUE strings, typed like the config's defaults; ConfigError lists fields."""
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or key not in fields:
            raise ConfigError(f"--option {item!r}: expected KEY=VALUE with KEY one of {sorted(fields)}")
        default = fields[key].default
        if isinstance(default, bool):
            out[key] = text.lower() in ("1", "true", "yes")
        elif isinstance(default, (int, float, str)):
            try:
                out[key] = type(default)(text)
            except ValueError:
                raise ConfigError(f"--option {key}: {text!r} is not a valid {type(default).__name__}") from None
        else:
            raise ConfigError(f"--option {key}: only scalar fields can be overridden")
    return out


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and its finished worker processes."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def summary_markdown(summary: dict) -> str:
    lines = [
        f"# M1 (SKEL) on LASA — {summary['method']}",
        "",
        f"Command: `{summary['command']}`",
        "",
        f"Wall {summary['wall_seconds']:.1f} s (CPU {summary['cpu_seconds']:.1f} s; "
        f"{summary['workers']} worker process(es) "
        f"× {summary['threads']} torch thread(s)), "
        f"{summary['fits']} fits, {summary['fits_per_minute']:.1f} fits/min; epochs {summary['config']['epochs']}.",
        "",
        f"Reference: {REFERENCE}.",
        "",
        "| set | fits | NSE median | NSE mean | NSE max | NSE > 1 | pos RMSE median (mm) | pos RMSE mean (mm) "
        "| train NSE median | max ρ(A) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, agg in summary["sets"].items():
        lines.append(
            f"| {name} | {agg['count']} | {agg['nse_median']:.4f} | {agg['nse_mean']:.4f} | {agg['nse_max']:.3f} "
            f"| {agg['n_nse_above_1']} | {agg['pos_rmse_mm_median']:.2f} | {agg['pos_rmse_mm_mean']:.2f} "
            f"| {agg['train_nse_median']:.4f} | {agg['spectral_radius_max']:.5f} |"
        )
    lines += ["", "| shape | n | NSE median | IQR (q25–q75) | max |", "|---|---|---|---|---|"]
    for agg in summary["sets"].values():
        for s, v in agg["per_shape"].items():
            lines.append(f"| {s} | {v['n']} | {v['median']:.4f} | {v['q25']:.4f}–{v['q75']:.4f} | {v['max']:.3f} |")
    if "rollouts" in summary:
        lines += [
            "",
            "Perturbed-start rollouts (trajectories.png): max final distance to the goal "
            f"{summary['rollouts']['max_final_dist_mm']:.3g} mm after {summary['rollouts']['horizon']}× "
            "the test length.",
        ]
    return "\n".join(lines) + "\n"


def plot_rollouts(run: mb.BenchmarkRun, folds: list, shapes: list[str], horizon: float) -> tuple[bytes, dict]:
    """trajectories.png bytes and per-panel final distances for the lowest fold of each shape."""
    from arm_imitation.paper.plots import rollout_panels

    panels, dists = [], {}
    for shape in shapes:
        i = min((i for i, f in enumerate(folds) if f.shape == shape), key=lambda i: folds[i].fold)
        model, idx = next((m, idx) for m, idx in run.models if i in idx)
        sub = [folds[j] for j in idx]
        span = float(np.ptp(folds[i].test[:, :2], axis=0).max())
        roll = protocol.perturbed_rollouts(model, sub, idx.index(i), 0.1 * span, horizon)
        rec = run.records[i]
        panels.append({**roll, "title": f"{shape} fold {folds[i].fold}: NSE {rec['nse']:.3f}"})
        dists[f"{shape}/{folds[i].fold}"] = float(roll["final_dist_mm"].max())
    return rollout_panels(panels), dists


def method_config(args, method, epochs: int):
    """The method's config from the options (ConfigError on a bad --option)."""
    fields = {
        "epochs": epochs,
        "seed": args.seed,
        "batch_size": args.batch_size,
        "workers": args.workers,
        "address": args.address,
        "threads": args.threads,
        "progress": not args.no_progress,
    }
    return method.config(**fields, **({"lr": args.lr} if args.lr else {}), **parse_options(method.config, args.option))


def run_summary(args, argv, cfg, run, n_fits: int, wall: float, cpu: float) -> dict:
    """summary.json: aggregates per set, configuration and timing."""
    for r in run.records:
        r["set"] = "multi" if r["shape"] in lasa.MULTI_SHAPES else "single"
    sets = {
        s: mb.summarize([r for r in run.records if r["set"] == s])
        for s in ("single", "multi")
        if any(r["set"] == s for r in run.records)
    }
    words = ["python", "tools/lasa_m1_benchmark.py", *(sys.argv[1:] if argv is None else argv)]
    return {
        "method": args.method,
        "command": " ".join(words),
        "config": dataclasses.asdict(cfg),
        "threads": args.threads,
        "workers": args.workers,
        "fits": n_fits,
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "fits_per_minute": 60.0 * n_fits / wall,
        "sets": sets,
        "train_seconds_definition": "training wall time of the fit's batch / number of fits in that batch "
        "(batches run concurrently on `workers` Ray workers; see wall_seconds)",
    }


def write_plots(args, run, folds, shapes: list[str], summary: dict) -> None:
    """boxplot_nse.png and trajectories.png (adds the rollouts' final distances to ``summary``)."""
    from arm_imitation.paper.plots import nse_boxplots

    box = nse_boxplots({args.method: run.records}, title=f"{len(folds)} fits")
    atomic_write_bytes(args.out / "boxplot_nse.png", box)
    default = shapes[:: max(1, math.ceil(len(shapes) / 6))][:6]
    plot_shapes = args.plot_shapes if args.plot_shapes is not None else default
    if plot_shapes:
        png, dists = plot_rollouts(run, folds, plot_shapes, horizon=5.0)
        atomic_write_bytes(args.out / "trajectories.png", png)
        summary["rollouts"] = {"horizon": 5.0, "max_final_dist_mm": max(dists.values()), "per_panel": dists}


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        shapes, fold_ids, epochs = selection(args)
        method = get_method(args.method)
        cfg = method_config(args, method, epochs)
    except (ArmImitationError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    folds = protocol.make_folds(shapes, fold_ids)
    t0, c0 = time.perf_counter(), cpu_seconds()
    run = method.run(folds, cfg)
    summary = run_summary(args, argv, cfg, run, len(folds), time.perf_counter() - t0, cpu_seconds() - c0)
    atomic_write_json(args.out / "results.json", run.records)
    if not args.no_plots:
        write_plots(args, run, folds, shapes, summary)
    atomic_write_json(args.out / "summary.json", summary)
    text = summary_markdown(summary)
    atomic_write_bytes(args.out / "summary.md", text.encode())
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
