"""Closed-loop study on the arm: per-job table, overall medians, paired comparison, Fig. 4(c) and Fig. 5.

    python tools/closed_loop_study.py [--shapes Angle CShape ...] [--variants vertical table]
        [--methods m2_coupling m2_linear bc m2_linear:c1=10 ...] [--seeds 0 1 2] [--folds 6 | all]
        [--scenario NAME ...] [--n-perturbed N] [--n-pushes N] [--max-iters N] [--threads T]
        [--work DIR] [--out DIR] [--fig5-shape Angle] [--metric nse_task|nse_state] [--quick]

For every shape × variant × method spec × seed × fold (fold k = held-out demo k) it records the
demos once (cached in --work), trains via train-policy's API, rolls out via rollout-policy's API and
writes to --out: results.json (one record per job), table.md (per shape × variant × method: median
nominal nse_task and converged counts per scenario, plus an overall block with medians and 95 %
bootstrap CIs over shapes/seeds/folds), fig4c_closed_loop_nse.png (boxplot of nominal NSE per
method, clipped at 1, outlier counts annotated) and fig5_trajectories.png (end-effector paths from
perturbed starts for M2 and BC on one shape). Jobs already done in --work are reused.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
from tqdm import tqdm

from arm_imitation.atomic import atomic_write_bytes, atomic_write_json
from arm_imitation.errors import ArmImitationError
from arm_imitation.eval.scenarios import SCENARIOS, ScenarioConfig
from arm_imitation.eval.scoring import bootstrap_median_ci
from arm_imitation.eval.stats import paired_comparison
from arm_imitation.paper.closed_loop.study import Job, StudyConfig, ensure_demos, jobs, parse_method, run_job

DEFAULT_METHODS = ("m2_coupling", "m2_linear", "bc")
QUICK = dict(max_iters=25, n_perturbed=3, n_pushes=2)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--shapes", nargs="+", default=["Angle", "CShape", "Sine", "WShape"])
    p.add_argument("--variants", nargs="+", default=["vertical", "table"], choices=["vertical", "table"])
    p.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS), help="name[:key=val,...]")
    p.add_argument("--seeds", nargs="+", type=int, default=[0])
    p.add_argument("--folds", nargs="+", default=["6"], help="held-out demo indices 0..6, or 'all'")
    p.add_argument("--scenario", action="append", choices=SCENARIOS, help="repeatable (default all)")
    d = ScenarioConfig()
    p.add_argument("--n-perturbed", type=int, default=d.n_perturbed)
    p.add_argument("--n-pushes", type=int, default=d.n_pushes)
    p.add_argument("--max-iters", type=int, help="train-policy --max-iters (default: its own)")
    p.add_argument("--threads", type=int, default=1, help="torch and MuJoCo threads per job")
    p.add_argument("--workers", type=int, default=1, help="jobs run in parallel processes (demos are recorded first)")
    p.add_argument("--work", type=Path, default=Path("results/closed_loop/work"), help="demo + run cache")
    p.add_argument("--out", type=Path, default=Path("results/closed_loop"))
    p.add_argument("--fig5-shape", help="shape of the Fig. 5 trajectory plot (default: the first)")
    p.add_argument("--metric", default="nse_task", choices=("nse_task", "nse_state"), help="Fig. 4(c) metric")
    p.add_argument("--quick", action="store_true", help="smoke run: 1 shape, vertical, 1 seed/fold, tiny iters")
    p.add_argument("--no-plots", action="store_true")
    return p


def study_config(args: argparse.Namespace) -> StudyConfig:
    folds = list(range(7)) if args.folds == ["all"] else [int(k) for k in args.folds]
    if args.quick:
        args.shapes, args.variants, args.seeds, folds = args.shapes[:1], args.variants[:1], args.seeds[:1], folds[:1]
        args.max_iters = args.max_iters or QUICK["max_iters"]
        args.n_perturbed, args.n_pushes = (
            min(args.n_perturbed, QUICK["n_perturbed"]),
            min(args.n_pushes, QUICK["n_pushes"]),
        )
    scen = tuple(s for s in SCENARIOS if not args.scenario or s in args.scenario)
    return StudyConfig(
        tuple(args.shapes),
        tuple(args.variants),
        tuple(parse_method(m) for m in args.methods),
        tuple(args.seeds),
        tuple(folds),
        scen,
        ScenarioConfig(n_perturbed=args.n_perturbed, n_pushes=args.n_pushes),
        args.max_iters,
        args.threads,
    )


def _nse(rec: dict, metric: str = "nse_task") -> float:
    v = rec["scenarios"].get("nominal", {}).get(f"{metric}_median")
    return np.inf if v is None else float(v)


def _fmt(x: float) -> str:
    return "inf" if not np.isfinite(x) else f"{x:.3g}"


def table_md(records: list[dict], scenarios: tuple[str, ...]) -> str:
    """Per shape × variant × method row: nominal median nse_task, converged k/n per scenario, plant ρ."""
    head = (
        ["shape", "variant", "method", "nominal nse_task"]
        + [f"{s} conv" for s in scenarios]
        + ["V monotone", "plant ρ (pass)", "ρ(A_CL)", "train s"]
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["shape"], r["variant"], r["method"]), []).append(r)
    for (shape, variant, method), rs in groups.items():
        cells = [shape, variant, method, _fmt(float(np.median([_nse(r) for r in rs])))]
        for s in scenarios:
            cells.append(f"{sum(r['scenarios'][s]['converged'] for r in rs)}/{sum(r['scenarios'][s]['n'] for r in rs)}")
        mono = [
            (r["scenarios"][s].get("lyapunov_monotone"), r["scenarios"][s].get("lyapunov_checked"))
            for r in rs
            for s in scenarios
        ]
        cells.append(
            f"{sum(m or 0 for m, _ in mono)}/{sum(c or 0 for _, c in mono)}" if any(c for _, c in mono) else "-"
        )
        rho = [r["plant_check"]["rho_plant"] for r in rs]
        cells.append(
            "n/a" if None in rho else f"{np.median(rho):.4f} ({sum(r['plant_check']['passed'] for r in rs)}/{len(rs)})"
        )
        rm = [r["plant_check"]["rho_model"] for r in rs]
        cells.append("-" if None in rm else f"{np.median(rm):.4f}")
        cells.append(f"{sum(r['train_s'] for r in rs):.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def overall(records: list[dict], scenarios: tuple[str, ...]) -> dict:
    """Per (variant, method) and per method over all variants: median nominal nse_task [95 % CI], counts."""
    out = {}
    keys = sorted({(r["variant"], r["method"]) for r in records}) + sorted({("all", r["method"]) for r in records})
    for variant, method in keys:
        rs = [r for r in records if r["method"] == method and variant in ("all", r["variant"])]
        med, lo, hi = bootstrap_median_ci([_nse(r) for r in rs])
        conv = {
            s: [sum(r["scenarios"][s]["converged"] for r in rs), sum(r["scenarios"][s]["n"] for r in rs)]
            for s in scenarios
        }
        out[f"{variant}/{method}"] = {
            "n_jobs": len(rs),
            "nse_task_nominal_median": med,
            "ci95": [lo, hi],
            "converged": conv,
            "plant_passed": [sum(r["plant_check"]["passed"] for r in rs), len(rs)],
        }
    return out


def paired_vs(records: list[dict], reference: str = "bc") -> dict:
    """Per method ≠ reference: paired (shape, variant, seed, fold) nominal-NSE differences method − reference
    (median, 95 % bootstrap CI, Wilcoxon p; a failure counts as inf, both failing as a tie). {} if the
    reference did not run."""
    key = lambda r: (r["shape"], r["variant"], r["seed"], r["fold"])  # noqa: E731
    ref = {key(r): _nse(r) for r in records if r["method"] == reference}
    out = {}
    for method in dict.fromkeys(r["method"] for r in records if r["method"] != reference):
        pairs = [(_nse(r), ref[key(r)]) for r in records if r["method"] == method and key(r) in ref]
        pairs = [(a, b) if np.isfinite(a) or np.isfinite(b) else (0.0, 0.0) for a, b in pairs]
        if pairs:
            out[method] = paired_comparison(*zip(*pairs))
    return out


def paired_md(block: dict, reference: str = "bc") -> str:
    lines = [
        f"| method | pairs | median of (method − {reference}) [95% CI] | method lower in | Wilcoxon p |",
        "|---|---|---|---|---|",
    ]
    for m, c in block.items():
        lines.append(
            f"| {m} | {c['n']} | {c['median']:.3g} [{c['lo']:.3g}, {c['hi']:.3g}] | "
            f"{c['fraction_values_lower']:.0%} | {c['wilcoxon_p']:.3g} |"
        )
    return "\n".join(lines)


def overall_md(block: dict, scenarios: tuple[str, ...]) -> str:
    head = (
        ["variant/method", "jobs", "median nominal nse_task [95% CI]"]
        + [f"{s} conv" for s in scenarios]
        + ["plant pass"]
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k, b in block.items():
        lo, hi = b["ci95"]
        cells = [k, str(b["n_jobs"]), f"{_fmt(b['nse_task_nominal_median'])} [{_fmt(lo)}, {_fmt(hi)}]"]
        cells += [f"{c}/{n}" for c, n in (b["converged"][s] for s in scenarios)]
        cells.append("{}/{}".format(*b["plant_passed"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _save_fig(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def fig4c(records: list[dict], methods: list[str], metric: str, path: Path) -> None:
    """Boxplot of per-job nominal NSE per method, clipped at 1; '+k' = k values > 1 (incl. failures)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(1.4 * len(methods) + 2, 3.5))
    data = [[_nse(r, metric) for r in records if r["method"] == m] for m in methods]
    ax.boxplot([np.minimum(d, 1.0) for d in data], showfliers=True)
    ax.set_xticks(range(1, len(methods) + 1), methods, rotation=20)
    for i, d in enumerate(data, 1):
        ax.plot(i + np.linspace(-0.12, 0.12, len(d)), np.minimum(d, 1.0), ".", color="tab:blue", alpha=0.6)
        n_out = int(np.sum(np.asarray(d) > 1))
        ax.text(i, 1.04, f"{n_out} > 1", ha="center", fontsize=8)
    ax.set_ylim(0, 1.12)
    ax.set_ylabel(f"closed-loop nominal {metric} (clipped at 1)")
    ax.set_title(f"Fig. 4(c) equivalent: {len(records)} jobs")
    _save_fig(fig, path)
    plt.close(fig)


def fig5(work: Path, cfg: StudyConfig, shape: str, path: Path) -> None:
    """End-effector paths from perturbed starts (rollout.simulate) for one M2 and the BC run of ``shape``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from arm_imitation.eval.evaluate import load_run
    from arm_imitation.eval.scenarios import build_batch
    from arm_imitation.sim.engine import EngineConfig, simulate

    picks = [m for m in cfg.methods if m.name.startswith("m2")][:1] + [m for m in cfg.methods if m.name == "bc"][:1]
    variant, seed, fold = cfg.variants[0], cfg.seeds[0], cfg.folds[0]
    fig, axes = plt.subplots(1, len(picks), figsize=(4.2 * len(picks), 4), squeeze=False)
    sc = ScenarioConfig(n_perturbed=max(cfg.scenario.n_perturbed, 1), seed=cfg.scenario.seed)
    for ax, m in zip(axes[0], picks):
        job = Job(shape, variant, m, seed, fold)
        lr = load_run(job.run_dir(work), work / "demos" / variant / shape)
        case = lr.cases[0]
        res = simulate(
            lr.plant,
            lr.policy,
            build_batch(lr.plant, case, ("perturbed",), sc, m.label),
            EngineConfig(threads=cfg.threads),
        )
        ax.plot(1e3 * case.ee[:, 0], 1e3 * case.ee[:, 1], "k--", lw=2, label=f"demo {case.index}")
        for i in range(res.ee.shape[0]):
            ax.plot(1e3 * res.ee[i, :, 0], 1e3 * res.ee[i, :, 1], lw=0.8, alpha=0.8)
            ax.plot(1e3 * res.ee[i, 0, 0], 1e3 * res.ee[i, 0, 1], "o", ms=2, color="tab:red")
        ax.plot(*(1e3 * lr.plant.goal_xy), "k*", ms=10, label="goal")
        ax.set_title(f"{m.label} on {shape}/{variant}")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7)
    _save_fig(fig, path)
    plt.close(fig)


def write_report(out: Path, records: list[dict], cfg: StudyConfig, meta: dict) -> dict:
    block, paired = overall(records, cfg.scenarios), paired_vs(records)
    atomic_write_json(
        out / "results.json", {"meta": meta, "records": records, "overall": block, "paired_vs_bc": paired}
    )
    text = (
        f"# Closed-loop study\n\ncommand: `{meta['command']}`\n\nwall time {meta['wall_s']:.0f} s, "
        f"{len(records)} jobs\n\n## Per shape × variant × method (median over seeds/folds; counts summed)\n\n"
        f"{table_md(records, cfg.scenarios)}\n\n## Overall (median over shapes × seeds × folds, 95% bootstrap CI;"
        f" failures count as inf)\n\n{overall_md(block, cfg.scenarios)}\n\n## Paired against BC (same shape, variant,"
        f" seed, fold; nominal nse_task)\n\n{paired_md(paired) if paired else 'BC not in this run.'}\n"
    )
    atomic_write_bytes(out / "table.md", text.encode())
    return block


def run_jobs(todo: list[Job], work: Path, cfg: StudyConfig, workers: int):
    """Yield job records as they finish; with workers > 1, demos are recorded first, then jobs fan out."""
    if workers <= 1:
        yield from (run_job(job, work, cfg) for job in todo)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    for variant, shape in dict.fromkeys((j.variant, j.shape) for j in todo):
        ensure_demos(work / "demos", variant, shape)
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        yield from (f.result() for f in as_completed([pool.submit(run_job, job, work, cfg) for job in todo]))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    try:
        cfg = study_config(args)
        todo = jobs(cfg)
        records = []
        meta = {
            "command": " ".join(["python tools/closed_loop_study.py", *(argv if argv is not None else sys.argv[1:])]),
            "config": {
                "shapes": cfg.shapes,
                "variants": cfg.variants,
                "methods": [m.label for m in cfg.methods],
                "seeds": cfg.seeds,
                "folds": cfg.folds,
                "scenarios": cfg.scenarios,
                "scenario": cfg.scenario.__dict__,
                "max_iters": cfg.max_iters,
                "threads": cfg.threads,
            },
        }
        args.out.mkdir(parents=True, exist_ok=True)
        for rec in tqdm(
            run_jobs(todo, args.work, cfg, args.workers), total=len(todo), unit="job", desc="closed-loop study"
        ):
            records.append(rec)
            write_report(args.out, records, cfg, {**meta, "wall_s": time.perf_counter() - t0, "complete": False})
        order = {(j.shape, j.variant, j.method.label, j.seed, j.fold): i for i, j in enumerate(todo)}
        records.sort(key=lambda r: order[(r["shape"], r["variant"], r["method"], r["seed"], r["fold"])])
        block = write_report(args.out, records, cfg, {**meta, "wall_s": time.perf_counter() - t0, "complete": True})
        if not args.no_plots:
            fig4c(records, [m.label for m in cfg.methods], args.metric, args.out / "fig4c_closed_loop_nse.png")
            fig5(args.work, cfg, args.fig5_shape or cfg.shapes[0], args.out / "fig5_trajectories.png")
    except ArmImitationError as exc:
        print(f"closed_loop_study: error: {exc}", file=sys.stderr)
        return 2
    print((args.out / "table.md").read_text())
    print(
        f"overall: {len(block)} groups; wrote {args.out}/results.json, table.md, figures; "
        f"{time.perf_counter() - t0:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
