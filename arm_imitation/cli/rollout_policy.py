"""`rollout-policy`: closed-loop MuJoCo rollouts of trained policies, scored, with a Rerun recording.

For each RUN_DIR (from train-policy) the held-out demos recorded in its config.json are read from
--demos (checked against the SHA-256 the run recorded), the arm is rebuilt from their attached MJCF,
and the scenarios (nominal, perturbed, pushes, mismatch; see arm_imitation.eval.scenarios) run in one
lock-step batch per held-out demo. Writes --out/metrics.json
``{"scenarios": {name: [records]}, "aggregate": {name: {label: stats}}, "plant_check": {run: ...}}``,
--out/comparison.json when several policy labels are given, and an .rrd (default --out/rollouts.rrd).
Exit codes: 0 done, 2 bad input (missing run/demos, mismatched checkpoint), 1 I/O failure.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from arm_imitation.cli.common import run_command
from arm_imitation.errors import CheckpointError, ConfigError
from arm_imitation.eval.scenarios import SCENARIOS, ScenarioConfig
from arm_imitation.eval.scoring import Criteria


def build_parser() -> argparse.ArgumentParser:
    """All options of `rollout-policy` (cli.py only delegates to :func:`main`)."""
    p = argparse.ArgumentParser(
        prog="rollout-policy",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="train-policy run directories")
    p.add_argument(
        "--demos",
        type=Path,
        help="demo folder: DIR/<Shape> or DIR holding <Shape>/ "
        "(default: the run's config.json data.demo_dir, else demos/)",
    )
    p.add_argument(
        "--scenario",
        action="append",
        choices=SCENARIOS + ("all",),
        metavar="NAME",
        help=f"repeatable; one of {list(SCENARIOS) + ['all']} (default all)",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder for metrics.json / comparison.json")
    d = ScenarioConfig()
    p.add_argument("--n-perturbed", type=int, default=d.n_perturbed, help="perturbed starts per held-out demo")
    p.add_argument("--perturb-radius", type=float, default=d.perturb_radius, help="m, end-effector start offset")
    p.add_argument("--n-pushes", type=int, default=d.n_pushes, help="push rollouts per held-out demo")
    p.add_argument("--push-force", type=float, default=d.push_force, help="N, on a link's centre of mass")
    p.add_argument("--push-steps", type=int, default=d.push_steps, help="control periods a push lasts")
    p.add_argument("--extra-time", type=float, default=d.extra_time, help="s simulated past the demo's end")
    p.add_argument("--seed", type=int, default=0, help="seed of the scenario draws")
    p.add_argument("--threads", type=int, default=0, help="MuJoCo batch threads (0: all CPUs)")
    rrd = p.add_mutually_exclusive_group()
    rrd.add_argument("--rrd", type=Path, metavar="PATH", help="Rerun recording (default OUT/rollouts.rrd)")
    rrd.add_argument("--no-rrd", action="store_true", help="write no Rerun recording")
    view = p.add_mutually_exclusive_group()
    view.add_argument(
        "--connect",
        metavar="URL",
        nargs="?",
        const="rerun+http://127.0.0.1:9876/proxy",
        help="also stream to a running viewer (falls back to the file with a warning)",
    )
    view.add_argument("--serve", action="store_true", help="also serve the recording over gRPC for viewers")
    return p


def scenario_list(chosen: list[str] | None) -> tuple[str, ...]:
    """Selected scenarios in canonical order ('all' or nothing: every scenario)."""
    if not chosen or "all" in chosen:
        return SCENARIOS
    return tuple(s for s in SCENARIOS if s in chosen)


def _observer(args: argparse.Namespace):
    """The Rerun observer asked for, or None (--no-rrd)."""
    if args.no_rrd:
        if args.connect or args.serve:
            raise ConfigError("--connect/--serve need a recording; drop --no-rrd")
        return None
    try:
        from arm_imitation.viz.observer import RerunConfig, RerunObserver
    except ImportError as exc:  # the viewer integration is optional: never lose the run over it
        print(f"rollout-policy: warning: no Rerun recording ({exc}); metrics are still written", file=sys.stderr)
        return None
    path = args.rrd or args.out / "rollouts.rrd"
    mode = "connect" if args.connect else "serve" if args.serve else "save"
    kw = {"url": args.connect} if args.connect else {}
    return RerunObserver(RerunConfig(mode=mode, path=path, **kw))


def _print_table(comparison: dict, plant_checks: dict, labels: list[str]) -> None:
    scen = [s for s in SCENARIOS if s in comparison]
    head = f"{'policy':24s}" + "".join(f" | {s:>28s}" for s in scen) + " | plant ρ (pass)"
    print(head + "\n" + "-" * len(head))
    for label in labels:
        cells = []
        for s in scen:
            st = comparison[s].get(label)
            if st is None:
                cells.append(f" | {'-':>28s}")
                continue
            med = st["nse_task_median"]
            cells.append(
                f" | {st['converged']:3d}/{st['n']:<3d} conv {st['diverged']:3d} div "
                f"{'inf' if med is None else f'{med:.3g}':>7s}"
            )
        rhos = [c["rho_plant"] for c in plant_checks.values() if c.get("label") == label]
        ok = sum(bool(c["passed"]) for c in plant_checks.values() if c.get("label") == label)
        rho = "n/a" if not rhos or None in rhos else f"{np.median(rhos):.4f} ({ok}/{len(rhos)})"
        print(f"{label:24s}" + "".join(cells) + f" | {rho}")
    print("cells: converged/n, diverged, median nse_task (failures count as inf)")


def run(args: argparse.Namespace) -> dict:
    """Evaluate every run; returns the metrics dict (also written to --out)."""
    from arm_imitation.atomic import atomic_write_json
    from arm_imitation.eval.evaluate import EvalConfig, evaluate_runs

    cfg = EvalConfig(
        scenarios=scenario_list(args.scenario),
        scenario=ScenarioConfig(
            n_perturbed=args.n_perturbed,
            perturb_radius=args.perturb_radius,
            n_pushes=args.n_pushes,
            push_force=args.push_force,
            push_steps=args.push_steps,
            extra_time=args.extra_time,
            seed=args.seed,
        ),
        criteria=Criteria(),
        threads=args.threads,
    )
    missing = [str(r) for r in args.runs if not (r / "config.json").is_file()]
    if missing:
        raise CheckpointError(f"not train-policy run directories (no config.json): {missing}")
    observer = _observer(args)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        metrics = evaluate_runs(args.runs, args.demos, cfg, [observer] if observer else [])
    finally:
        if observer is not None:
            observer.close()
    metrics["rrd"] = None if observer is None else str(observer.path)
    atomic_write_json(args.out / "metrics.json", metrics)
    if len(metrics["policies"]) > 1:
        atomic_write_json(
            args.out / "comparison.json",
            {"policies": metrics["policies"], "aggregate": metrics["aggregate"], "plant_check": metrics["plant_check"]},
        )
    return metrics


def _rollout(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    metrics = run(args)
    _print_table(metrics["aggregate"], metrics["plant_check"], metrics["policies"])
    failed = [k for k, c in metrics["plant_check"].items() if not c["passed"]]
    if failed:
        print(f"plant check FAILED (real closed loop not stable at the goal, ρ >= 1): {failed}")
    where = f"; recording {metrics['rrd']} (open with `rerun {metrics['rrd']}`)" if metrics["rrd"] else ""
    print(
        f"\n{sum(len(v) for v in metrics['scenarios'].values())} rollouts in {time.perf_counter() - t0:.1f} s; "
        f"metrics {args.out / 'metrics.json'}{where}"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of `rollout-policy`; returns the process exit code."""
    return run_command(build_parser(), argv, _rollout)


if __name__ == "__main__":
    sys.exit(main())
