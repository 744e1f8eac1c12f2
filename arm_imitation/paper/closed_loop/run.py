"""Closed-loop study on the arm (command line): jobs, then the report and Fig. 4(c), Fig. 5.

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

from tqdm import tqdm

from arm_imitation.errors import ArmImitationError
from arm_imitation.eval.scenarios import SCENARIOS, ScenarioConfig
from arm_imitation.paper.closed_loop.figures import fig4c, fig5
from arm_imitation.paper.closed_loop.report import write_report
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
