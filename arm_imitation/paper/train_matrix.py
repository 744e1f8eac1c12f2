"""Train M2-coupling, M2-linear and BC on several shapes and both arm variants; print a table of
training time and torque-space imitation error (deployed policy vs the expert's labels).

    python tools/train_matrix.py [--shapes Angle CShape ...] [--variants vertical table]
        [--methods m2_coupling m2_linear bc] [--demos DIR] [--out DIR] [--max-iters N] [--threads T]
        [--decoder learned|projection] [--state joint|task] [--seed S]

Demos missing under DIR/<variant>/<Shape> are recorded first (record-demos defaults). Results go to
OUT/results.json (one record per run) and the table to stdout. Closed-loop scores: rollout-policy.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from arm_imitation.arguments import Accumulate
from arm_imitation.atomic import atomic_write_json
from arm_imitation.learn.config import TrainSettings
from arm_imitation.learn.training import train
from arm_imitation.paper.closed_loop.study import ensure_demos

DEFAULT_SHAPES = ("Angle", "CShape", "Sine", "WShape", "GShape", "Leaf_1", "Snake", "Worm")
METHODS = {
    "m2_coupling": dict(method="m2", alpha="coupling"),
    "m2_linear": dict(method="m2", alpha="linear"),
    "bc": dict(method="bc"),
}


def run_one(folder: Path, out: Path, method: str, args) -> dict:
    s = TrainSettings(
        demo_dir=folder,
        out=out,
        max_iters=args.max_iters,
        threads=args.threads,
        seed=args.seed,
        decoder=args.decoder,
        state=args.state,
        progress=False,
        **METHODS[method],
    )
    t0 = time.perf_counter()
    code, m = train(s, overwrite=True)
    rec = {
        "exit": code,
        "status": m["status"],
        "iterations": m["iterations"],
        "train_s": m["wall_time_s"],
        "total_s": time.perf_counter() - t0,
        "ms_per_iter": m["ms_per_iter"],
        "train_rmse_nm": m["imitation"]["train"]["all"]["rmse_nm"],
        "heldout_rmse_nm": m["imitation"]["heldout"]["all"]["rmse_nm"],
        "heldout_clean_rmse_nm": m["imitation"]["heldout"]["clean"]["rmse_nm"],
        "heldout_nse_dev": m["imitation"]["heldout"]["all"]["nse_dev"],
        "rho_A_CL": None,
    }
    if (out / "certificate.json").exists():
        rec["rho_A_CL"] = json.loads((out / "certificate.json").read_text())["spectral_radius"]
    return rec


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--shapes", nargs="+", action=Accumulate, default=list(DEFAULT_SHAPES))
    p.add_argument(
        "--variants", nargs="+", action=Accumulate, default=["vertical", "table"], choices=["vertical", "table"]
    )
    p.add_argument("--methods", nargs="+", action=Accumulate, default=list(METHODS), choices=list(METHODS))
    p.add_argument("--demos", type=Path, default=Path("demos/matrix"))
    p.add_argument("--out", type=Path, default=Path("runs/matrix"))
    p.add_argument("--max-iters", type=int, default=TrainSettings.max_iters)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--decoder", default="learned", choices=("learned", "projection"))
    p.add_argument("--state", default="joint", choices=("joint", "task"))
    args = p.parse_args()
    rows = []
    hdr = (
        f"{'variant':8} {'shape':8} {'method':12} {'status':9} {'iters':>5} {'train s':>7} {'ms/it':>6} "
        f"{'train RMSE':>10} {'held RMSE':>9} {'held clean':>10} {'held NSEdev':>11} {'rho(A_CL)':>9}"
    )
    print(hdr, flush=True)
    for variant in args.variants:
        for shape in args.shapes:
            folder = ensure_demos(args.demos, variant, shape)
            for method in args.methods:
                rec = {
                    "variant": variant,
                    "shape": shape,
                    "method": method,
                    **run_one(folder, args.out / variant / f"{shape}_{method}", method, args),
                }
                rows.append(rec)
                rho = "-" if rec["rho_A_CL"] is None else f"{rec['rho_A_CL']:.4f}"
                print(
                    f"{variant:8} {shape:8} {method:12} {rec['status']:9} {rec['iterations']:5d} "
                    f"{rec['train_s']:7.1f} {rec['ms_per_iter']:6.1f} {rec['train_rmse_nm']:10.4f} "
                    f"{rec['heldout_rmse_nm']:9.4f} {rec['heldout_clean_rmse_nm']:10.4f} "
                    f"{rec['heldout_nse_dev']:11.4f} {rho:>9}",
                    flush=True,
                )
                atomic_write_json(args.out / "results.json", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
