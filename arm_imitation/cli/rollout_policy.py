"""`rollout-policy`: closed-loop MuJoCo rollouts of trained policies, scored, with a Rerun recording.

For each RUN_DIR (from train-policy) the held-out demos recorded in its config.json are read from
--demos (checked against the SHA-256 the run recorded), the arm is rebuilt from their attached MJCF,
and the scenarios (nominal, perturbed, pushes, mismatch; see arm_imitation.eval.scenarios) run in one
lock-step batch per held-out demo. Writes --out/metrics.json
``{"scenarios": {name: [records]}, "aggregate": {name: {label: stats}}, "plant_check": {run: ...}}``,
--out/comparison.json when several policy labels are given, --out/settings.json (every evaluation
setting: ``--config`` it to evaluate again), --out/trajectories.png (end-effector paths per policy and
scenario) and --out/scores.png (nse_task per scenario), and an .rrd (default --out/rollouts.rrd). An
--out that already holds metrics.json (or the .rrd) is refused unless --overwrite; --out is checked
before any rollout, and is never a train-policy run directory (its metrics.json holds the training
metrics: write the evaluation beside or below it, e.g. RUN/eval) nor replaces a metrics.json or
comparison.json that is not an evaluation's, even with --overwrite.
Exit codes: 0 done, 2 bad input (missing run/demos, mismatched or edited checkpoint, earlier
evaluation in --out, unusable --out), 1 I/O failure, or with --strict a failed plant check (the
metrics are written first).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from arm_imitation.cli.common import run_command
from arm_imitation.cli.options import CONFIG_HELP, HelpFormatter, add_settings, config_file, merged_settings
from arm_imitation.errors import CheckpointError, ConfigError, OutputError, PlantCheckError
from arm_imitation.eval.config import SCENARIOS, EvalConfig, ScenarioConfig, TubeConfig
from arm_imitation.eval.scoring import Criteria
from arm_imitation.learn.handover import HandoverConfig


def build_parser() -> argparse.ArgumentParser:
    """All options of `rollout-policy` (scenario, score and run options come from the settings classes)."""
    p = argparse.ArgumentParser(
        prog="rollout-policy", description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter
    )
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="train-policy run directories")
    p.add_argument(
        "--demos",
        type=Path,
        help="demo folder: DIR/<Shape> or DIR holding <Shape>/ "
        "(default: the run's config.json data.demo_dir, else demos/)",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder (metrics, comparison, settings, figures)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier evaluation in --out")
    p.add_argument("--config", type=Path, metavar="FILE", help=CONFIG_HELP)
    p.add_argument(
        "--scenario",
        action="append",
        choices=SCENARIOS + ("all",),
        metavar="NAME",
        help=f"repeatable, accumulates; one of {list(SCENARIOS) + ['all']} (default: all)",
    )
    add_settings(p.add_argument_group("scenarios"), ScenarioConfig)
    add_settings(p.add_argument_group("scores"), Criteria)
    add_settings(p.add_argument_group("plant section of the certificate"), TubeConfig)
    add_settings(p.add_argument_group("handover supervisor (M2)"), HandoverConfig)
    add_settings(p, EvalConfig)
    rrd = p.add_mutually_exclusive_group()
    rrd.add_argument("--rrd", type=Path, metavar="PATH", help="Rerun recording (default: OUT/rollouts.rrd)")
    rrd.add_argument("--no-rrd", action="store_true", help="write no Rerun recording")
    view = p.add_mutually_exclusive_group()
    view.add_argument("--view", action="store_true", help="also open a desktop Rerun viewer (else: the file only)")
    view.add_argument(
        "--connect",
        metavar="URL",
        nargs="?",
        const="rerun+http://127.0.0.1:9876/proxy",
        help="also stream to a running viewer at URL (default URL rerun+http://127.0.0.1:9876/proxy; "
        "falls back to the file with a warning)",
    )
    view.add_argument("--serve", action="store_true", help="also serve the recording over gRPC for viewers")
    p.add_argument("--no-figures", action="store_true", help="write no trajectories.png / scores.png")
    return p


def scenario_list(chosen: list[str] | None) -> tuple[str, ...] | None:
    """Selected scenarios in canonical order ('all': every scenario; nothing: None, not chosen)."""
    if not chosen:
        return None
    if "all" in chosen:
        return SCENARIOS
    return tuple(s for s in SCENARIOS if s in chosen)


def eval_config(args: argparse.Namespace) -> EvalConfig:
    """EvalConfig of the defaults, the --config file and the options given, in that order."""
    file = config_file(args)
    top = {k: v for k, v in file.items() if k not in ("scenario", "criteria", "certificate", "supervisor")}
    scenarios = scenario_list(args.scenario)
    if scenarios is not None:
        top["scenarios"] = scenarios
    return merged_settings(
        EvalConfig,
        args,
        top,
        scenario=merged_settings(ScenarioConfig, args, file.get("scenario")),
        criteria=merged_settings(Criteria, args, file.get("criteria")),
        certificate=merged_settings(TubeConfig, args, file.get("certificate")),
        supervisor=merged_settings(HandoverConfig, args, file.get("supervisor")),
    )


def _observer(args: argparse.Namespace):
    """The Rerun observer asked for, or None (--no-rrd)."""
    if args.no_rrd:
        if args.connect or args.serve or args.view:
            raise ConfigError("--view/--connect/--serve need a recording; drop --no-rrd")
        return None
    try:
        from arm_imitation.viz.observer import RerunConfig, RerunObserver
    except ImportError as exc:  # the viewer integration is optional: never lose the run over it
        print(f"rollout-policy: warning: no Rerun recording ({exc}); metrics are still written", file=sys.stderr)
        return None
    mode = "spawn" if args.view else "connect" if args.connect else "serve" if args.serve else "save"
    kw = {"url": args.connect} if args.connect else {}
    observer = RerunObserver(RerunConfig(mode=mode, path=_rrd_path(args), **kw))
    if mode == "serve" and observer.viewer_url:
        url = observer.viewer_url
        print(f"rollout-policy: serving the recording at {url} (connect a viewer: `rerun {url}`)")
    return observer


def _rrd_path(args: argparse.Namespace) -> Path:
    return args.rrd or args.out / "rollouts.rrd"


def _check_out(args: argparse.Namespace) -> None:
    """--out: a writable folder, not a train-policy run directory, whose metrics.json / comparison.json
    (if any) are an earlier evaluation's; refuse to replace that evaluation (or recording) unless
    --overwrite."""
    from arm_imitation.paths import check_output_dir, check_replaceable_json
    from arm_imitation.rundir import is_run

    out = check_output_dir(args.out)
    if out.is_dir() and is_run(out):
        raise OutputError(
            f"--out {out} is a train-policy run directory: its metrics.json holds the training metrics; "
            f"write the evaluation elsewhere, e.g. --out {out / 'eval'}"
        )
    check_replaceable_json(out / "metrics.json", ("policies", "scenarios", "aggregate"), "--out")
    check_replaceable_json(out / "comparison.json", ("policies", "aggregate"), "--out")
    targets = (args.out / "metrics.json",) + (() if args.no_rrd else (_rrd_path(args),))
    taken = [p for p in targets if p.exists()]
    if taken and not args.overwrite:
        raise ConfigError(
            f"{', '.join(map(str, taken))} already hold an evaluation; pass --overwrite to replace it "
            "or choose another --out"
        )


def _cell(st: dict | None) -> str:
    if st is None:
        return f" | {'-':>28s}"
    med = st["nse_task_median"]
    med = "inf" if med is None else f"{med:.3g}"
    return f" | {st['converged']:3d}/{st['n']:<3d} conv {st['diverged']:3d} div {med:>7s}"


def _num(x, fmt: str = "{:.3g}") -> str:
    return "-" if x is None else fmt.format(x)


def _extra_cells(comparison: dict, plant_checks: dict, label: str) -> str:
    """model nse (vs plant), mismatch vs expert, V monotone of the converged rollouts, plant ρ (pass) and
    plant certificate of one label."""
    nom, mis = comparison.get("nominal", {}).get(label, {}), comparison.get("mismatch", {}).get(label, {})
    model = f"{_num(nom.get('model_nse_task_median'))} ({_num(nom.get('model_vs_plant_nse_state_median'))})"
    within, settles = mis.get("within_tol_of_expert"), mis.get("final_dist_mm_median")
    vs_expert = (
        f"{within}/{mis['n']} ({_num(mis.get('end_vs_expert_mm_median'), '{:.1f}')})" if within is not None else "-"
    )
    if within is None and label.startswith("expert") and settles is not None:
        vs_expert = f"settles {settles:.1f} mm"
    checks = [c for c in plant_checks.values() if c.get("label") == label]
    rhos = [c.get("rho_plant") for c in checks]
    ok = sum(bool(c.get("passed")) for c in checks)
    rho = "-" if not checks else "n/a" if None in rhos else f"{np.median(rhos):.4f} ({ok}/{len(rhos)})"
    certs = [c["plant_certificate"] for c in checks if c.get("plant_certificate", {}).get("passed") is not None]
    cert = "-" if not certs else f"{np.median([c['decrease_fraction'] for c in certs]):.2f} "
    cert += f"({sum(c['passed'] for c in certs)}/{len(certs)})" if certs else ""
    per = [comparison[s].get(label, {}) for s in comparison]
    judged = [p for p in per if p.get("lyapunov_checked_converged") is not None]
    k, n = (sum(p[f"lyapunov_{key}_converged"] for p in judged) for key in ("monotone", "checked"))
    mono = f"{k}/{n}" if judged else "-"
    return f" | {model:>15s} | {vs_expert:>14s} | {mono:>11s} | {rho:>15s} | {cert}"


def _print_table(metrics: dict) -> None:
    """One row per policy label and per expert row: the scenarios' cells and the diagnostics."""
    comparison, plant_checks = metrics["aggregate"], metrics["plant_check"]
    expert = metrics.get("expert") or {"policies": [], "aggregate": {}}
    scen = [s for s in SCENARIOS if s in comparison]
    head = f"{'policy':24s}" + "".join(f" | {s:>28s}" for s in scen)
    head += f" | {'model nse (plant)':>15s} | {'mismatch~expert':>14s} | {'V monotone':>11s} | {'plant ρ (pass)':>15s}"
    head += " | plant cert (pass)"
    print(head + "\n" + "-" * len(head))
    for label in metrics["policies"]:
        cells = "".join(_cell(comparison[s].get(label)) for s in scen)
        print(f"{label:24s}{cells}{_extra_cells(comparison, plant_checks, label)}")
    for label in expert["policies"]:
        cells = "".join(_cell(expert["aggregate"].get(s, {}).get(label)) for s in scen)
        print(f"{label:24s}{cells}{_extra_cells(expert['aggregate'], {}, label)}")
    for label in metrics["policies"]:
        if "handovers" in comparison[scen[0]].get(label, {}):
            handed = ", ".join(f"{s} {comparison[s][label]['handovers']}/{comparison[s][label]['n']}" for s in scen)
            why = Counter()
            for s in scen:
                why.update(comparison[s][label].get("handover_reasons", {}))
            reasons = ", ".join(f"{reason} {count}" for reason, count in why.items()) or "-"
            print(f"{label}: rollouts handed to the goal regulator: {handed} (why: {reasons})")
    print(
        "cells: converged/n, diverged, median nse_task (failures count as inf); model nse: the model's own "
        "closed loop vs the demo (nse_task), in brackets the plant vs the model (nse_state); mismatch~expert: "
        "mismatch rollouts ending within the tolerance of where the expert settles (median mm; for the expert: "
        "its median distance from the goal); V monotone: converged rollouts along which zᵀPz never rises by more "
        "than the criteria's tolerance per period; plant cert: "
        "fraction of tube states where V decreases over one real period (passed runs)"
    )


def run(args: argparse.Namespace) -> dict:
    """Evaluate every run; returns the metrics dict (also written to --out with its settings and figures)."""
    from arm_imitation.atomic import atomic_write_json
    from arm_imitation.eval.evaluate import evaluate_runs
    from arm_imitation.settings import settings_to_dict

    cfg = eval_config(args)
    _check_out(args)
    missing = [str(r) for r in args.runs if not (r / "config.json").is_file()]
    if missing:
        raise CheckpointError(f"not train-policy run directories (no config.json): {missing}")
    observer = _observer(args)
    args.out.mkdir(parents=True, exist_ok=True)
    results: list = []
    failure = None
    try:
        metrics = evaluate_runs(args.runs, args.demos, cfg, [observer] if observer else [], results)
    except PlantCheckError as exc:  # strict: write everything first, then fail
        metrics, failure = exc.metrics, exc
    finally:
        if observer is not None:
            observer.close()
    metrics["rrd"] = None if observer is None else str(observer.path)
    atomic_write_json(args.out / "metrics.json", metrics)
    atomic_write_json(args.out / "settings.json", settings_to_dict(cfg))
    if len(metrics["policies"]) > 1:
        atomic_write_json(
            args.out / "comparison.json",
            {"policies": metrics["policies"], "aggregate": metrics["aggregate"], "plant_check": metrics["plant_check"]},
        )
    elif args.overwrite:
        (args.out / "comparison.json").unlink(missing_ok=True)  # of the evaluation --overwrite replaced
    if not args.no_figures:
        _write_figures(args.out, metrics, results)
    if failure is not None:
        _print_table(metrics)
        raise failure
    return metrics


def _write_figures(out: Path, metrics: dict, results: list) -> None:
    from arm_imitation.atomic import atomic_write_bytes
    from arm_imitation.viz.figures import evaluation_figures

    for name, png in evaluation_figures(metrics, results).items():
        atomic_write_bytes(out / name, png)


def _failed_certificates(metrics: dict) -> dict[str, str]:
    """Run name -> "decrease fraction < pass fraction" for each failed plant section of the certificate."""
    out = {}
    for name, check in metrics["plant_check"].items():
        cert = check.get("plant_certificate") or {}
        if cert.get("passed") is False:
            out[name] = f"{cert['decrease_fraction']:.0%} < {cert['tube']['pass_fraction']:.0%}"
    return out


def _rollout(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    metrics = run(args)
    _print_table(metrics)
    failed = [k for k, c in metrics["plant_check"].items() if not c["passed"]]
    if failed:
        print(f"plant check FAILED (real closed loop not stable at the goal, ρ >= 1): {failed}")
    weak = _failed_certificates(metrics)
    if weak:
        print(f"plant section of the certificate FAILED (tube states where V decreases over one period): {weak}")
    where = f"; recording {metrics['rrd']} (open with `rerun {metrics['rrd']}`)" if metrics["rrd"] else ""
    verdict = f"; plant certificate FAILED for {sorted(weak)}" if weak else ""
    n = sum(len(v) for v in metrics["scenarios"].values())
    print(f"\n{n} rollouts in {time.perf_counter() - t0:.1f} s{verdict}; metrics {args.out / 'metrics.json'}{where}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of `rollout-policy`; returns the process exit code."""
    return run_command(build_parser(), argv, _rollout, failures=((PlantCheckError, "strict"),))


if __name__ == "__main__":
    sys.exit(main())
