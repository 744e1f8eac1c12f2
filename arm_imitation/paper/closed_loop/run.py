"""Closed-loop study on the arm (command line): jobs, then the report and Fig. 4(c), Fig. 5.

    python tools/closed_loop_study.py [--shapes Angle CShape ...] [--variants vertical table]
        [--methods m2_coupling m2_linear bc m2_linear:c1=10 ...] [--seeds 0 1 2] [--folds 6 | all]
        [--scenario NAME ...] [--n-perturbed N] [--n-pushes N] [--max-iters N] [--threads T]
        [--work DIR] [--out DIR] [--fig5-shape Angle] [--metric nse_task|nse_state] [--quick]

For every shape × variant × method spec × seed × fold (fold k = held-out demo k) it records the
demos once (cached in --work), trains and rolls out through the library, one Ray task per job (a
local Ray by default, a cluster with --address; see ``arm_imitation.sweep``), and writes to --out as
jobs finish: results.parquet (one row per finished job), results.json (one record per job),
table.md (per shape × variant × method: median nominal nse_task and converged counts per scenario,
plus an overall block with medians and 95 % bootstrap CIs over shapes/seeds/folds),
fig4c_closed_loop_nse.png (boxplot of nominal NSE per method, clipped at 1, outlier counts
annotated) and fig5_trajectories.png (end-effector paths from perturbed starts for M2 and BC on one
shape). Jobs already done in --work (same configuration, same data, same code: the package version
and the digest of its source) are reused; a job whose training settings match a finished run
already in its run folder (same demo files, same code) is only evaluated again, so a change to the
evaluation settings alone does not retrain (the record says ``training_reused``). Any change to the
package's source runs everything again. Failed jobs are listed with their tracebacks.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from arm_imitation.arguments import Accumulate
from arm_imitation.errors import ArmImitationError, ConfigError
from arm_imitation.eval.scenarios import SCENARIOS, ScenarioConfig
from arm_imitation.paper.closed_loop.figures import fig4c, fig5
from arm_imitation.paper.closed_loop.report import write_report
from arm_imitation.paper.closed_loop.study import (
    MARKER,
    Job,
    StudyConfig,
    job_config,
    jobs,
    parse_method,
    record_shape,
    run_job,
    study_from_dict,
)
from arm_imitation.sweep.grid import read_grid
from arm_imitation.sweep.runner import RunnerConfig, Task, run
from arm_imitation.sweep.store import Store, job_key, run_resumable, write_table

DEFAULT_METHODS = ("m2_coupling", "m2_linear", "bc")
QUICK = dict(max_iters=25, round_iters=10, n_perturbed=3, n_pushes=2)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--shapes", nargs="+", action=Accumulate, default=["Angle", "CShape", "Sine", "WShape"])
    p.add_argument(
        "--variants", nargs="+", action=Accumulate, default=["vertical", "table"], choices=["vertical", "table"]
    )
    p.add_argument("--methods", nargs="+", action=Accumulate, default=list(DEFAULT_METHODS), help="name[:key=val,...]")
    p.add_argument("--seeds", nargs="+", action=Accumulate, type=int, default=[0])
    p.add_argument("--folds", nargs="+", action=Accumulate, default=["6"], help="held-out demo indices 0..6, or 'all'")
    p.add_argument("--scenario", action="append", choices=SCENARIOS, help="repeatable (default all)")
    d = ScenarioConfig()
    p.add_argument("--n-perturbed", type=int, default=d.n_perturbed)
    p.add_argument("--n-pushes", type=int, default=d.n_pushes)
    p.add_argument("--max-iters", type=int, help="train-policy --max-iters (default: its own)")
    p.add_argument("--round-iters", type=int, help="train-policy --round-iters (default: its own)")
    p.add_argument("--threads", type=int, default=1, help="torch and MuJoCo threads per job")
    p.add_argument(
        "--grid", type=Path, help="grid file (TOML or JSON) with the study's keys; replaces the options above"
    )
    p.add_argument("--workers", type=int, help="CPUs of the local Ray (default: every core)")
    p.add_argument("--address", help="an existing Ray cluster, host:port (default: RAY_ADDRESS, else a local Ray)")
    p.add_argument("--retries", type=int, default=2, help="extra attempts of a failed or lost job")
    p.add_argument("--serial", action="store_true", help="run the jobs one by one in this process (no Ray)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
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
        args.round_iters = args.round_iters or QUICK["round_iters"]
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
        args.round_iters,
    )


def _runner(args: argparse.Namespace, desc: str) -> RunnerConfig:
    backend = "inline" if args.serial else "ray"
    return RunnerConfig(
        workers=args.workers,
        address=args.address,
        retries=args.retries,
        backend=backend,
        progress=not args.no_progress,
        desc=desc,
    )


def record_all(todo: list[Job], work: Path, args: argparse.Namespace) -> dict[tuple[str, str], str]:
    """Record every (variant, shape) of ``todo`` not recorded yet (as sweep tasks); {(variant, shape): data
    fingerprint}."""
    pairs = list(dict.fromkeys((j.variant, j.shape) for j in todo))
    new = [(v, s) for v, s in pairs if not (work / "demos" / v / s / MARKER).exists()]
    tasks = [Task(job_key(["record", v, s]), record_shape, (work / "demos", v, s), f"{v}/{s}") for v, s in new]
    outs = run(tasks, _runner(args, "record demos"))
    bad = [o for o in outs if not o.ok]
    if bad:
        raise ConfigError("recording failed for " + ", ".join(o.task.label for o in bad) + ":\n" + bad[0].error)
    return {(v, s): record_shape(work / "demos", v, s) for v, s in pairs}


def study_tasks(todo: list[Job], work: Path, cfg: StudyConfig, data: dict) -> list[Task]:
    """One sweep task per job, keyed by its configuration and its demos' fingerprint."""
    return [
        Task(
            job_key(job_config(j, cfg), data[(j.variant, j.shape)]),
            run_job,
            (j, work, cfg),
            f"{j.variant}/{j.shape}/{j.method.label}/s{j.seed}_f{j.fold}",
        )
        for j in todo
    ]


def _meta(cfg: StudyConfig, argv: list[str] | None) -> dict:
    words = ["python tools/closed_loop_study.py", *(argv if argv is not None else sys.argv[1:])]
    config = {
        "shapes": cfg.shapes,
        "variants": cfg.variants,
        "methods": [m.label for m in cfg.methods],
        "seeds": cfg.seeds,
        "folds": cfg.folds,
        "scenarios": cfg.scenarios,
        "scenario": cfg.scenario.__dict__,
        "max_iters": cfg.max_iters,
        "threads": cfg.threads,
    }
    return {"command": " ".join(words), "config": config}


def run_study(args: argparse.Namespace, cfg: StudyConfig, meta: dict) -> tuple[list[dict], list[dict]]:
    """Run the study's jobs (skipping finished ones), keeping the report current; (ok values, failed records)."""
    t0, todo = time.perf_counter(), jobs(cfg)
    tasks = study_tasks(todo, args.work, cfg, record_all(todo, args.work, args))
    order = {t.key: i for i, t in enumerate(tasks)}

    def publish(records: list[dict], complete: bool = False) -> None:
        ok = [r for r in sorted(records, key=lambda r: order[r["key"]]) if r["status"] == "ok"]
        failed = [r for r in records if r["status"] != "ok"]
        info = {
            **meta,
            "wall_s": time.perf_counter() - t0,
            "complete": complete,
            "failed": [r["label"] for r in failed],
        }
        write_report(args.out, [r["value"] for r in ok], cfg, info)
        write_table(args.out / "results.parquet", [{"key": r["key"], **r["value"]} for r in ok])

    records, skipped = run_resumable(tasks, _runner(args, "closed-loop study"), Store(args.work / "jobs"), publish)
    publish(records, complete=True)
    print(f"closed_loop_study: {skipped} finished jobs reused, {len(tasks) - skipped} run", file=sys.stderr)
    failed = [r for r in records if r["status"] != "ok"]
    for r in failed:
        print(
            f"closed_loop_study: job {r['label']} failed after {r['attempts']} attempts:\n{r['error']}", file=sys.stderr
        )
    return [r["value"] for r in records if r["status"] == "ok"], failed


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    try:
        cfg = study_from_dict(read_grid(args.grid)) if args.grid else study_config(args)
        args.out.mkdir(parents=True, exist_ok=True)
        values, failed = run_study(args, cfg, _meta(cfg, argv))
        if not args.no_plots and values:
            fig4c(values, [m.label for m in cfg.methods], args.metric, args.out / "fig4c_closed_loop_nse.png")
            fig5(args.work, cfg, args.fig5_shape or cfg.shapes[0], args.out / "fig5_trajectories.png")
    except ArmImitationError as exc:
        print(f"closed_loop_study: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("closed_loop_study: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    print((args.out / "table.md").read_text())
    print(f"wrote {args.out}/results.json, results.parquet, table.md, figures; {time.perf_counter() - t0:.1f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
