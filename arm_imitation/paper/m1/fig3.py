"""Fig. 3 equivalent: SKEL vs LKIS rollouts from the held-out demo start and from perturbed starts.

    python tools/fig3_skel_vs_lkis.py --out DIR [--shapes Angle Sine WShape GShape] [--fold 0]
        [--epochs N] [--horizon 3] [--half-width 0.1] [--seed 0] [--threads 1] [--quick]

For each shape, fold ``--fold`` (the held-out demo) of the docs/method.md LASA protocol is trained with
SKEL (tools/lasa_m1_benchmark.py's runner, all shapes in one batched model) and with LKIS (same
protocol and seeds). Both models are simulated for ceil(horizon × T_test) steps from the held-out
demo's first state and from a 3 × 3 grid of perturbed starts (square of half-width
``--half-width`` × the demo's largest position extent, ``m1_lasa.perturbed_starts``).
Writes atomically into DIR:
  fig3_skel_vs_lkis.png  one row per shape, columns SKEL | LKIS: demo (black), model from the demo
                         start (red dashed), from perturbed starts (red dotted); paths are clipped for
                         display to 3 demo extents around the goal (diverging rollouts leave the box)
  fig3.json              config and one record per rollout: shape, method, start ("demo" or
                         "perturbed"), index, start position (mm), final distance to the goal (mm),
                         diverged (non-finite, or ends farther from the goal than it started),
                         reached_goal (final distance < 5 % of the demo extent); per-fit test NSE
  fig3.md                per shape × method: test NSE, rollouts diverged / reached the goal
--quick: 1 shape (the first), 30 epochs unless --epochs is given.
"""

from __future__ import annotations

import argparse
import math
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
from arm_imitation.paper.m1.methods import get_method
from arm_imitation.task import lasa

METHODS = ("skel", "lkis")
DEFAULT_SHAPES = ("Angle", "Sine", "WShape", "GShape")
QUICK_EPOCHS = 30
GOAL_FRACTION, DISPLAY_EXTENTS = 0.05, 3.0


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--shapes", nargs="+", action=Accumulate, default=list(DEFAULT_SHAPES))
    p.add_argument("--fold", type=int, default=0, help="held-out demo 0-6 (default 0)")
    p.add_argument("--epochs", type=int, help="training epochs of both methods (default: each method's own)")
    p.add_argument("--horizon", type=float, default=3.0, help="rollout length in multiples of the test demo length")
    p.add_argument("--half-width", type=float, default=0.1, help="perturbation half-width / demo extent")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--quick", action="store_true", help=f"smoke: first shape only, {QUICK_EPOCHS} epochs")
    p.add_argument("--out", type=Path, required=True)
    return p.parse_args(argv)


def check_args(args: argparse.Namespace) -> list[str]:
    """Selected shapes after --quick; ConfigError on bad names, fold, horizon, half-width or epochs."""
    shapes = list(dict.fromkeys(args.shapes[:1] if args.quick else args.shapes))
    for s in shapes:
        lasa.check_shape_name(s)
    if args.fold not in protocol.FOLDS:
        raise ConfigError(f"--fold must be one of {list(protocol.FOLDS)}, got {args.fold}")
    if not (args.horizon > 0 and args.half_width > 0) or (args.epochs is not None and args.epochs < 1):
        raise ConfigError(
            f"need --horizon > 0, --half-width > 0, --epochs >= 1; got {args.horizon}, {args.half_width}, {args.epochs}"
        )
    if args.quick and args.epochs is None:
        args.epochs = QUICK_EPOCHS
    return shapes


def train(method: str, folds: list[protocol.FoldData], epochs: int | None, seed: int) -> mb.BenchmarkRun:
    """One batched fit of ``method`` ("skel" | "lkis") over ``folds`` (runner of lasa_m1_benchmark.py)."""
    m = get_method(method)
    opts = {"seed": seed, "workers": 1, "progress": False, **({"epochs": epochs} if epochs else {})}
    return m.run(folds, m.config(**opts))


def _extent(fold: protocol.FoldData) -> float:
    return float(np.ptp(fold.test[:, :2], axis=0).max())


def rollout_records(method: str, fold: protocol.FoldData, roll: dict, half_width_mm: float) -> list[dict]:
    """One record per rollout (demo start first, then the perturbed grid) from perturbed_rollouts output;
    start positions are the commanded starts (mm), not the model's reconstruction of them."""
    paths = np.concatenate([roll["pred"][None], roll["perturbed"]])
    starts = np.concatenate([fold.test[:1], protocol.perturbed_starts(fold, half_width_mm)])[:, :2]
    extent, out = _extent(fold), []
    for i, (path, start) in enumerate(zip(paths, starts)):
        end = path[-1, :2]
        final = float(np.linalg.norm(end)) if np.all(np.isfinite(end)) else math.inf
        diverged = not np.all(np.isfinite(path)) or final > float(np.linalg.norm(start))
        out.append(
            {
                "shape": fold.shape,
                "fold": fold.fold,
                "method": method,
                "start": "demo" if i == 0 else "perturbed",
                "index": i,
                "start_xy_mm": [float(v) for v in start],
                "final_dist_mm": final if math.isfinite(final) else None,
                "diverged": bool(diverged),
                "reached_goal": bool(final < GOAL_FRACTION * extent),
            }
        )
    return out


def display_panel(method: str, fold: protocol.FoldData, roll: dict, nse: float, recs: list[dict]) -> dict:
    """rollout_panels input with paths clipped to DISPLAY_EXTENTS demo extents (non-finite → NaN)."""
    lim = DISPLAY_EXTENTS * _extent(fold)

    def clip(a: np.ndarray) -> np.ndarray:
        return np.clip(np.where(np.isfinite(a), a, np.nan), -lim, lim)

    n_div = sum(r["diverged"] for r in recs)
    return {
        "test": fold.test,
        "pred": clip(roll["pred"]),
        "perturbed": clip(roll["perturbed"]),
        "title": f"{method.upper()} — {fold.shape} (demo {fold.fold} held out): NSE {nse:.3f}, "
        f"{n_div}/{len(recs)} diverged",
    }


def run_method(
    method: str, folds: list[protocol.FoldData], args: argparse.Namespace
) -> tuple[list[dict], list[dict], list[dict]]:
    """(panels, rollout records, fit records) of one method over all folds."""
    run = train(method, folds, args.epochs, args.seed)
    panels, rolls = [], []
    for i, fold in enumerate(folds):
        model, idx = next((m, idx) for m, idx in run.models if i in idx)
        sub = [folds[j] for j in idx]
        half = args.half_width * _extent(fold)
        roll = protocol.perturbed_rollouts(model, sub, idx.index(i), half, args.horizon)
        recs = rollout_records(method, fold, roll, half)
        panels.append(display_panel(method, fold, roll, run.records[i]["nse"], recs))
        rolls += recs
    fits = [
        {k: r[k] for k in ("shape", "fold", "nse", "train_nse", "spectral_radius", "epochs")} | {"method": method}
        for r in run.records
    ]
    return panels, rolls, fits


def markdown(fits: list[dict], rolls: list[dict], cmd: str) -> str:
    lines = [
        "# Fig. 3 equivalent: SKEL vs LKIS from perturbed starts",
        "",
        f"Command: `{cmd}`",
        "",
        "| shape | method | test NSE | ρ(A) | demo-start final dist (mm) | perturbed diverged "
        "| perturbed reached goal |",
        "|---|---|---|---|---|---|---|",
    ]
    for f in fits:
        rs = [r for r in rolls if (r["shape"], r["method"]) == (f["shape"], f["method"])]
        pert = [r for r in rs if r["start"] == "perturbed"]
        d0 = rs[0]["final_dist_mm"]
        lines.append(
            f"| {f['shape']} | {f['method']} | {f['nse']:.4f} | {f['spectral_radius']:.5f} "
            f"| {'inf' if d0 is None else f'{d0:.3g}'} | {sum(r['diverged'] for r in pert)}/{len(pert)} "
            f"| {sum(r['reached_goal'] for r in pert)}/{len(pert)} |"
        )
    lines += [
        "",
        f"diverged: non-finite or ends farther from the goal than it started; reached goal: final distance "
        f"< {GOAL_FRACTION:.0%} of the demo's extent.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        shapes = check_args(args)
    except ArmImitationError as exc:
        print(f"fig3_skel_vs_lkis: error: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    folds = protocol.make_folds(shapes, [args.fold])
    results = {m: run_method(m, folds, args) for m in METHODS}
    from arm_imitation.paper.plots import rollout_panels

    panels = [results[m][0][i] for i in range(len(folds)) for m in METHODS]  # row per shape: SKEL | LKIS
    rolls = [r for m in METHODS for r in results[m][1]]
    fits = [f for i in range(len(folds)) for f in (results[m][2][i] for m in METHODS)]
    cmd = " ".join(["python", "tools/fig3_skel_vs_lkis.py", *(sys.argv[1:] if argv is None else argv)])
    doc = {
        "command": cmd,
        "shapes": shapes,
        "fold": args.fold,
        "epochs": args.epochs,
        "horizon": args.horizon,
        "half_width_fraction": args.half_width,
        "seed": args.seed,
        "wall_seconds": time.perf_counter() - t0,
        "fits": fits,
        "rollouts": rolls,
    }
    atomic_write_bytes(args.out / "fig3_skel_vs_lkis.png", rollout_panels(panels, ncols=len(METHODS)))
    atomic_write_json(args.out / "fig3.json", doc)
    text = markdown(fits, rolls, cmd)
    atomic_write_bytes(args.out / "fig3.md", text.encode())
    print(text)
    print(f"wrote {args.out}/fig3_skel_vs_lkis.png, fig3.json, fig3.md ({doc['wall_seconds']:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
