"""Coupling-layer scale degeneracy: does the deployed torque policy u = α(x, Kφ(x)) imitate the demos?

The gauge (v, B, K, s) -> (c v, B/c, c K, s − log c) leaves J_SE' and the first term of J_SL unchanged
and shrinks |ṽ − K z̃|² by c², so the paper's loss can drift to c -> 0 and lose its imitation term.
This trains M2-coupling with and without the two remedies (s normalised to s(0) = 0; the
torque-space term c4 |ũ − α(x̃, K φ(x̃))|²) and prints, per variant: the torque RMSE of the deployed
policy on train and held-out demos, the gauge indicators ‖B‖₂, ‖K‖₂, the median exp(s(x)) over the
data, and the two imitation terms at the end.

    python tools/ablate_degeneracy.py --demos DIR/<Shape> [--max-iters N] [--init random|ls] [--lr LR]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from arm_imitation.atomic import atomic_write_json
from arm_imitation.learn import policies
from arm_imitation.learn.checkpoint import load_policy_files
from arm_imitation.learn.config import TrainSettings
from arm_imitation.learn.dataset import DatasetConfig, load_dataset
from arm_imitation.learn.training import train

VARIANTS = {  # name: (s_mode, s_max, c4)
    "paper: free s unbounded, c4=0": ("free", None, 0.0),
    "free s (|s|<=2), c4=0": ("free", 2.0, 0.0),
    "normalized s, c4=0": ("normalized", 2.0, 0.0),
    "free s unbounded, c4=1": ("free", None, 1.0),
    "normalized s, c4=1 (default)": ("normalized", 2.0, 1.0),
}


@torch.no_grad()
def gauge(run: Path, demo_dir: Path) -> dict:
    cfg, tens = load_policy_files(run)
    model = policies.rebuild(cfg, tens)
    _, B, K, _ = model.matrices()
    data = load_dataset(demo_dir, DatasetConfig(state=cfg["state_space"], holdout=tuple(cfg["data"]["holdout"])))
    x = torch.from_numpy(data.train.x / np.asarray(cfg["normalization"]["x_scale"]))[None]
    s, _ = model.alpha.scale_shift(x)
    return {
        "B_norm": float(torch.linalg.matrix_norm(B[0], 2)),
        "K_norm": float(torch.linalg.matrix_norm(K[0], 2)),
        "median_exp_s": float(torch.exp(s).median()),
    }


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--demos", type=Path, required=True, help="one shape's demo folder")
    p.add_argument("--out", type=Path, default=Path("runs/ablation"), help="folder of the variants' runs")
    p.add_argument("--max-iters", type=int, default=1500, help="Adam iterations per variant")
    p.add_argument("--init", choices=("ls", "random"), default="random", help="M2 start")
    p.add_argument("--seed", type=int, default=0, help="model seed")
    p.add_argument("--lr", type=float, default=3e-3, help="Adam step size")
    p.add_argument("--warmup", type=int, default=0, help="iterations of lr warm-up")
    return p.parse_args(argv)


def run_variant(name: str, s_mode: str, s_max, c4: float, args) -> dict:
    """Train one variant and measure its gauge and imitation terms."""
    out = args.out / name.split(":")[0].replace(" ", "_").replace("(", "").replace(")", "").replace("|", "")
    s = TrainSettings(
        demo_dir=args.demos,
        out=out,
        s_mode=s_mode,
        s_max=s_max,
        c4=c4,
        max_iters=args.max_iters,
        patience=0,
        init=args.init,
        seed=args.seed,
        lr=args.lr,
        warmup=args.warmup,
        progress=False,
    )
    _, m = train(s, overwrite=True)
    last = m["final_loss"]
    return {
        "variant": name,
        "iterations": m["iterations"],
        "train_rmse_nm": m["imitation"]["train"]["all"]["rmse_nm"],
        "heldout_rmse_nm": m["imitation"]["heldout"]["all"]["rmse_nm"],
        **gauge(out, args.demos),
        "sl_imit": last["sl_imit"],
        "u_imit": last["u_imit"],
    }


def main(argv=None) -> int:
    args = parse_args(argv)
    print(
        f"{'variant':32} {'iters':>5} {'train RMSE':>10} {'held RMSE':>9} {'|B|':>8} {'|K|':>8} "
        f"{'med e^s':>8} {'sl_imit':>9} {'u_imit':>9}",
        flush=True,
    )
    rows = []
    for name, (s_mode, s_max, c4) in VARIANTS.items():
        r = run_variant(name, s_mode, s_max, c4, args)
        rows.append(r)
        print(
            f"{name:32} {r['iterations']:5d} {r['train_rmse_nm']:10.4f} {r['heldout_rmse_nm']:9.4f} "
            f"{r['B_norm']:8.3g} {r['K_norm']:8.3g} {r['median_exp_s']:8.3g} {r['sl_imit']:9.3g} "
            f"{r['u_imit']:9.3g}",
            flush=True,
        )
    atomic_write_json(args.out / "ablation.json", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
