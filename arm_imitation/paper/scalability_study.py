"""Fig. 6: time to convergence vs system dimension n, ours (unconstrained) vs LMI-constrained PGD.

    python tools/scalability_study.py --out DIR [--n 4 8 16 32 64] [--repeats 3] [--methods ours pgd]
        [--tol 1e-2] [--max-seconds 600] [--solver SCS] [--threads 1] [--quick]

The system, demonstrations, methods and the convergence rule are documented in
arm_imitation/scalability.py (graph-Laplacian A, B = I, LQR expert; converged = relative imitation
error e(K) <= tol, identical for both methods). Each (n, repeat) uses its own demonstration seed and
initialisation seed = repeat. Before timing, both methods run once at n = 4 (warm-up, discarded).
A method that fails to converge within the limits at some n is not run at larger n.
Writes atomically into DIR:
  results.json   config, every run (with its e(K) and time histories), fitted slopes (all n and the
                 largest 3 n), median time per (method, n), speed ratios pgd / ours
  results.csv    one row per run
  scalability.png  log-log scatter of time to convergence vs n with least-squares lines and slopes
Timings are wall clock; by default every BLAS / torch pool is limited to --threads 1 so both methods
get one core. On shared cores they are noisy.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

from arm_imitation.arguments import Accumulate

QUICK_N, DEFAULT_N = (4, 8, 16), (4, 8, 16, 32, 64)
CSV_FIELDS = (
    "method",
    "n",
    "repeat",
    "converged",
    "iterations",
    "seconds",
    "setup_seconds",
    "seconds_per_iteration",
    "final_error",
    "rho_true",
)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, nargs="+", action=Accumulate, help=f"system dimensions (default {list(DEFAULT_N)})")
    p.add_argument("--repeats", type=int, default=3, help="runs per (method, n), seeds 0..repeats-1")
    p.add_argument("--methods", nargs="+", action=Accumulate, default=["ours", "pgd"], help="subset of: ours pgd")
    p.add_argument("--tol", type=float, default=1e-2, help="convergence: relative imitation error <= tol")
    p.add_argument("--max-seconds", type=float, default=600.0, help="per-run time limit")
    p.add_argument("--max-iters", type=int, default=5000, help="per-run iteration limit")
    p.add_argument("--solver", default="SCS", help="cvxpy SDP solver for PGD: SCS or CLARABEL")
    p.add_argument("--threads", type=int, default=1, help="threads of torch and the BLAS pools (default 1)")
    p.add_argument("--quick", action="store_true", help=f"smoke: n = {list(QUICK_N)}, 1 repeat")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    args = p.parse_args(argv)
    if args.threads < 1 or args.repeats < 1:
        p.error("--threads and --repeats must be >= 1")
    return args


def limit_threads(k: int) -> None:
    """Cap BLAS / OpenMP pools (must run before numpy is imported) and torch."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(k)
    import torch

    torch.set_num_threads(k)


def run_all(ns, methods, repeats, cfg) -> list[dict]:
    """Every (n, repeat, method) run as a dict (RunResult fields + repeat), printing one line each."""
    from arm_imitation.paper import scalability as sc

    warm = sc.make_demo(4, sc.DemoConfig(seed=0))
    for m in methods:
        sc.run_method(m, warm, cfg)
    rows, failed = [], set()
    for n in sorted(ns):
        for r in range(repeats):
            demo = sc.make_demo(n, sc.DemoConfig(seed=r))
            for m in methods:
                if m in failed:
                    continue
                res = sc.run_method(m, demo, sc.StudyConfig(**{**asdict(cfg), "seed": r}))
                row = {
                    **asdict(res),
                    "repeat": r,
                    "seconds_per_iteration": (res.seconds - res.setup_seconds) / max(res.iterations, 1),
                }
                rows.append(row)
                print(
                    f"n={n:4d} rep={r} {m:4s} converged={res.converged!s:5s} iters={res.iterations:5d} "
                    f"time={res.seconds:9.3f}s e={res.final_error:.2e} rho={res.rho_true:.3f}",
                    flush=True,
                )
                if not res.converged:
                    failed.add(m)
    return rows


def summarize(rows: list[dict], methods) -> dict:
    """Fitted log-log slope per method (converged runs), medians per n, speed ratio pgd/ours."""
    import numpy as np

    from arm_imitation.paper import scalability as sc

    out = {"fits": {}, "fits_largest_3_n": {}, "median_seconds": {}}
    for m in methods:
        ok = [r for r in rows if r["method"] == m and r["converged"]]
        ns = sorted({r["n"] for r in ok})
        out["median_seconds"][m] = {str(n): float(np.median([r["seconds"] for r in ok if r["n"] == n])) for n in ns}
        for key, sel in (("fits", ns), ("fits_largest_3_n", ns[-3:])):
            pts = [r for r in ok if r["n"] in sel]
            if len(sel) >= 2:
                slope, icpt = sc.fit_loglog([r["n"] for r in pts], [r["seconds"] for r in pts])
                out[key][m] = {"slope": slope, "intercept_log10": icpt, "n_points": len(pts), "n": sel}
    both = [n for n in out["median_seconds"].get("ours", {}) if n in out["median_seconds"].get("pgd", {})]
    out["speed_ratio_pgd_over_ours"] = {
        n: out["median_seconds"]["pgd"][n] / out["median_seconds"]["ours"][n] for n in both
    }
    if both:
        big = max(both, key=int)
        out["largest_n_both_converged"] = int(big)
        out["speed_ratio_at_largest_n"] = out["speed_ratio_pgd_over_ours"][big]
    return out


def plot(rows: list[dict], summary: dict, methods) -> bytes:
    """PNG bytes: log-log scatter + fitted lines with slopes in the legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker as mticker
    import numpy as np

    labels = {"ours": "ours (unconstrained, Adam)", "pgd": "PGD + SDP projection (Havens & Hu)"}
    fig, ax = plt.subplots(figsize=(5, 4))
    for m, color in zip(methods, ("tab:blue", "tab:red")):
        ok = [r for r in rows if r["method"] == m and r["converged"]]
        if not ok:
            continue
        ax.scatter([r["n"] for r in ok], [r["seconds"] for r in ok], color=color, s=18, alpha=0.7)
        fit = summary["fits"].get(m)
        if fit:
            xs = np.array([min(r["n"] for r in ok), max(r["n"] for r in ok)], float)
            ax.plot(
                xs,
                10 ** (fit["slope"] * np.log10(xs) + fit["intercept_log10"]),
                color=color,
                label=f"{labels.get(m, m)}: slope {fit['slope']:.2f}",
            )
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="system dimension n",
        ylabel="time to convergence (s)",
        title="Time to convergence (Fig. 6)",
    )
    ns = sorted({r["n"] for r in rows})
    ax.xaxis.set_major_locator(mticker.FixedLocator(ns))
    ax.xaxis.set_major_formatter(mticker.FixedFormatter([str(n) for n in ns]))
    ax.xaxis.set_minor_locator(mticker.NullLocator())
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    return buf.getvalue()


def csv_bytes(rows: list[dict]) -> bytes:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue().encode()


def print_slopes(summary: dict) -> None:
    """The fitted log-log slopes per method and the speed ratio at the largest common n."""
    for m, fit in summary["fits"].items():
        big = summary["fits_largest_3_n"][m]
        print(
            f"{m}: slope {fit['slope']:.3f} over {fit['n_points']} runs (n = {fit['n']}); "
            f"{big['slope']:.3f} over n = {big['n']}"
        )
    if "speed_ratio_at_largest_n" in summary:
        n, ratio = summary["largest_n_both_converged"], summary["speed_ratio_at_largest_n"]
        print(f"speed ratio pgd/ours at n={n}: {ratio:.2f}")


def main(argv=None) -> int:
    args = parse_args(argv)
    limit_threads(args.threads)
    from arm_imitation.atomic import atomic_write_bytes, atomic_write_json
    from arm_imitation.errors import ArmImitationError, ConfigError
    from arm_imitation.paper import scalability as sc

    ns = list(QUICK_N if args.quick and not args.n else (args.n or DEFAULT_N))
    repeats = 1 if args.quick else args.repeats
    try:
        bad = [m for m in args.methods if m not in sc.METHODS]
        if bad or min(ns) < 2:
            raise ConfigError(f"methods must be in {list(sc.METHODS)} and n >= 2; got {args.methods}, {ns}")
        cfg = sc.StudyConfig(tol=args.tol, max_seconds=args.max_seconds, max_iters=args.max_iters, solver=args.solver)
    except ArmImitationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = run_all(ns, args.methods, repeats, cfg)
    summary = summarize(rows, args.methods)
    doc = {
        "command": " ".join(["python", "tools/scalability_study.py", *sys.argv[1:]]),
        "n": ns,
        "repeats": repeats,
        "threads": args.threads,
        "study_config": asdict(cfg),
        "demo_config": asdict(sc.DemoConfig()),
        "wall_seconds": time.perf_counter() - t0,
        "load_average_1min_end": os.getloadavg()[0],
        "summary": summary,
        "runs": rows,
    }
    atomic_write_json(args.out / "results.json", doc)
    atomic_write_bytes(args.out / "results.csv", csv_bytes(rows))
    atomic_write_bytes(args.out / "scalability.png", plot(rows, summary, args.methods))
    print_slopes(summary)
    print(f"wrote {args.out}/results.json, results.csv, scalability.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
