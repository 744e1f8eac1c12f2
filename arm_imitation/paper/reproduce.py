"""Reproduce the paper's experiments (Fig. 3, 4(a,b), 4(c) + 5, 6) and write one markdown report.

    tools/reproduce_paper [--out DIR] [--only STEP ...] [--quick] [--force] [--m1-epochs N]

Steps, in order (each runs existing tools as subprocesses with this Python, into OUT/<step>/):
  fig4ab      tools/lasa_m1_benchmark.py for skel, lkis and soc (26 shapes × 7 folds; --quick: 2 × 2),
              then tools/compare_m1_baselines.py (paired comparison, the paper's claims)
  fig3        tools/fig3_skel_vs_lkis.py (SKEL vs LKIS from perturbed starts, 4 shapes; --quick: 1)
  fig4c_fig5  tools/closed_loop_study.py: M2 linear α (c1 = 1, 10, 100), M2 coupling α (c1 = 100) and BC
              on the MuJoCo arm, vertical variant, shapes Angle CShape Sine WShape, folds 0 3 6, seed 0
              (a stated subset of the 26-shape LOOCV; --quick: the tool's quick mode)
  fig6        tools/scalability_study.py (n = 4 … 64; --quick: 4, 8, 16)
A command is skipped when its output (results.json / comparison.json) exists, unless --force.
OUT defaults to results/paper (results/paper_quick with --quick) in the repository. Writes OUT/REPORT.md (the tools'
tables, links to their figures, the exact command lines and wall times) and OUT/<step>/reproduce_log.json.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from arm_imitation.atomic import atomic_write_bytes, atomic_write_json
from arm_imitation.errors import ArmImitationError, ConfigError

ROOT = Path(__file__).resolve().parents[3]

STEPS = ("fig4ab", "fig3", "fig4c_fig5", "fig6")
CLOSED_LOOP_METHODS = ("m2_linear", "m2_linear:c1=10", "m2_linear:c1=100", "m2_coupling:c1=100", "bc")
CLOSED_LOOP_SHAPES = ("Angle", "CShape", "Sine", "WShape")
CLOSED_LOOP_FOLDS = ("0", "3", "6")
LOG = "reproduce_log.json"


@dataclass(frozen=True)
class Command:
    """One tool run: argv after the Python executable (paths as given), and the file that marks it done."""

    label: str
    argv: tuple[str, ...]
    marker: Path


@dataclass(frozen=True)
class Step:
    """A figure step: its commands (run in order), markdown tables and PNG figures (relative to OUT)."""

    name: str
    title: str
    commands: tuple[Command, ...]
    tables: tuple[str, ...]
    figures: tuple[str, ...]


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--out", type=Path, help="output folder (default results/paper, or results/paper_quick with --quick)"
    )
    p.add_argument("--only", nargs="+", metavar="STEP", help=f"run only these steps, of {list(STEPS)}")
    p.add_argument("--quick", action="store_true", help="every tool in its quick (smoke) mode")
    p.add_argument("--force", action="store_true", help="rerun commands whose output already exists")
    p.add_argument("--m1-epochs", type=int, help="override the training epochs of the M1 steps (fig4ab, fig3)")
    return p.parse_args(argv)


def selected_steps(only: list[str] | None) -> list[str]:
    """Step names in run order; ConfigError listing the valid names for an unknown one."""
    bad = [s for s in only or [] if s not in STEPS]
    if bad:
        raise ConfigError(f"unknown step(s) {bad}; valid steps: {list(STEPS)}")
    return [s for s in STEPS if not only or s in only]


def _display(path: Path) -> str:
    """``path`` relative to the repository root when inside it (commands are run from the root)."""
    path = Path(os.path.abspath(path))  # no symlink resolution: keep .venv/bin/python as invoked
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def fig4ab_step(out: Path, quick: bool, epochs: int | None) -> Step:
    d = out / "fig4ab"
    extra = ["--quick"] if quick else []
    cmds = []
    for m in ("skel", "lkis", "soc"):
        ep = ["--epochs", str(epochs)] if epochs else (["--epochs", "2000"] if m == "soc" and not quick else [])
        thr = ["--threads", "1"] if m == "soc" else []
        cmds.append(
            Command(
                m,
                (
                    "-m",
                    "arm_imitation.paper.m1.benchmark",
                    "--method",
                    m,
                    *extra,
                    *ep,
                    *thr,
                    "--no-progress",
                    "--out",
                    _display(d / m),
                ),
                d / m / "results.json",
            )
        )
    runs = [a for m in ("skel", "lkis", "soc") for a in ("--run", f"{m}={_display(d / m)}")]
    cmds.append(
        Command("compare", ("-m", "arm_imitation.paper.m1.compare", *runs, "--out", _display(d)), d / "comparison.json")
    )
    return Step(
        "fig4ab",
        "Fig. 4(a,b): open-loop LASA NSE, SKEL vs LKIS vs SOC",
        tuple(cmds),
        ("fig4ab/comparison.md",),
        ("fig4ab/boxplot_nse.png",),
    )


def fig3_step(out: Path, quick: bool, epochs: int | None) -> Step:
    d = out / "fig3"
    argv = (
        "-m",
        "arm_imitation.paper.m1.fig3",
        *(["--quick"] if quick else []),
        *(["--epochs", str(epochs)] if epochs else []),
        "--out",
        _display(d),
    )
    return Step(
        "fig3",
        "Fig. 3: SKEL vs LKIS from perturbed starts",
        (Command("fig3", argv, d / "fig3.json"),),
        ("fig3/fig3.md",),
        ("fig3/fig3_skel_vs_lkis.png",),
    )


def fig4c_step(out: Path, quick: bool) -> Step:
    d = out / "fig4c_fig5"
    argv = (
        "-m",
        "arm_imitation.paper.closed_loop.report",
        "--methods",
        *CLOSED_LOOP_METHODS,
        "--shapes",
        *CLOSED_LOOP_SHAPES,
        "--variants",
        "vertical",
        "--folds",
        *CLOSED_LOOP_FOLDS,
        "--seeds",
        "0",
        "--workers",
        "2",
        *(["--quick"] if quick else []),
        "--work",
        _display(d / "work"),
        "--out",
        _display(d),
    )
    return Step(
        "fig4c_fig5",
        "Fig. 4(c) and Fig. 5: closed loop on the MuJoCo arm (M2 vs BC)",
        (Command("closed_loop", argv, d / "results.json"),),
        ("fig4c_fig5/table.md",),
        ("fig4c_fig5/fig4c_closed_loop_nse.png", "fig4c_fig5/fig5_trajectories.png"),
    )


def fig6_step(out: Path, quick: bool) -> Step:
    d = out / "fig6"
    argv = ("-m", "arm_imitation.paper.scalability_study", *(["--quick"] if quick else []), "--out", _display(d))
    return Step(
        "fig6",
        "Fig. 6: scalability vs LMI-constrained PGD",
        (Command("scalability", argv, d / "results.json"),),
        (),
        ("fig6/scalability.png",),
    )


def plan(out: Path, quick: bool, epochs: int | None = None) -> dict[str, Step]:
    """Every step's commands for output folder ``out``."""
    return {
        "fig4ab": fig4ab_step(out, quick, epochs),
        "fig3": fig3_step(out, quick, epochs),
        "fig4c_fig5": fig4c_step(out, quick),
        "fig6": fig6_step(out, quick),
    }


def command_line(cmd: Command) -> str:
    return shlex.join([_display(Path(sys.executable)), *cmd.argv])


def read_log(out: Path, step: str) -> dict:
    f = out / step / LOG
    return json.loads(f.read_text()) if f.is_file() else {}


def run_step(step: Step, out: Path, force: bool) -> list[dict]:
    """Run (or skip) each command; one log entry per command; stops the step at the first failure."""
    old, entries = read_log(out, step.name), []
    for cmd in step.commands:
        line = command_line(cmd)
        if cmd.marker.is_file() and not force:
            prev = old.get(cmd.label, {})
            entries.append({**prev, "label": cmd.label, "command": prev.get("command", line), "status": "skipped"})
            print(
                f"[reproduce] {step.name}/{cmd.label}: skipped ({_display(cmd.marker)} exists; --force reruns)",
                flush=True,
            )
            continue
        print(f"[reproduce] {step.name}/{cmd.label}: start: {line}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.run([sys.executable, *cmd.argv], cwd=ROOT).returncode
        wall = time.perf_counter() - t0
        ok = rc == 0 and cmd.marker.is_file()
        entries.append(
            {
                "label": cmd.label,
                "command": line,
                "status": "ran" if ok else "failed",
                "rc": rc,
                "wall_s": wall,
                "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            }
        )
        print(
            f"[reproduce] {step.name}/{cmd.label}: {'done' if ok else f'FAILED (rc {rc})'} in {wall:.1f} s", flush=True
        )
        if not ok:
            break
    atomic_write_json(out / step.name / LOG, {e["label"]: e for e in entries})
    return entries


def demote(md: str, levels: int = 2) -> str:
    """Markdown with every ATX heading pushed down ``levels`` levels (to nest a tool's report)."""
    return "\n".join("#" * levels + line if line.startswith("#") else line for line in md.splitlines())


def fig6_table(path: Path) -> str:
    """Slopes, median seconds per n and speed ratios from scalability_study.py's results.json."""
    s = json.loads(path.read_text())["summary"]
    lines = ["| method | log-log slope (all n) | slope (largest 3 n) | median seconds by n |", "|---|---|---|---|"]
    for m, fit in s["fits"].items():
        big = s["fits_largest_3_n"].get(m, {})
        meds = ", ".join(
            f"{n}: {v:.3g}" for n, v in sorted(s["median_seconds"].get(m, {}).items(), key=lambda kv: int(kv[0]))
        )
        lines.append(f"| {m} | {fit['slope']:.3f} | {big.get('slope', float('nan')):.3f} | {meds} |")
    ratio = s.get("speed_ratio_at_largest_n")
    lines += [
        "",
        f"Speed ratio PGD / ours at the largest n both converged (n = {s['largest_n_both_converged']}): {ratio:.2f}."
        if ratio is not None
        else "",
        "",
    ]
    return "\n".join(lines)


def step_section(step: Step, out: Path) -> str:
    """REPORT.md section: commands (status, wall time), figures (relative links), embedded tables."""
    log = read_log(out, step.name)
    lines = [f"## {step.name} — {step.title}", ""]
    if not log:
        return "\n".join(lines + ["Not run yet.", ""])
    lines += ["| command | status | wall (s) |", "|---|---|---|"]
    for cmd in step.commands:
        e = log.get(cmd.label, {"command": command_line(cmd), "status": "not run"})
        wall = f"{e['wall_s']:.1f}" if "wall_s" in e else "-"
        earlier = " (earlier run)" if e["status"] == "skipped" and "wall_s" in e else ""
        lines.append(f"| `{e['command']}` | {e['status']}{earlier} | {wall} |")
    lines.append("")
    lines += [f"![{Path(f).name}]({f})" for f in step.figures if (out / f).is_file()]
    lines.append("")
    for t in step.tables:
        if (out / t).is_file():
            lines += [f"Table from [{t}]({t}):", "", demote((out / t).read_text()), ""]
    if step.name == "fig6" and (out / "fig6" / "results.json").is_file():
        lines += [fig6_table(out / "fig6" / "results.json")]
    return "\n".join(lines)


def fig4ab_claims(out: Path) -> list[str]:
    """Verdicts on the paper's Fig. 4(a) claims (from comparison.json), when fig4ab has run."""
    f = out / "fig4ab" / "comparison.json"
    if not f.is_file():
        return []
    doc, lines = json.loads(f.read_text()), []
    for c in doc["claims"]:
        verdict = "not run" if c["agree"] is None else ("agree" if c["agree"] else "DISAGREE")
        ours = f"{c['ours']} of {c['ours_of']}" if "ours_of" in c and c["ours"] is not None else c["ours"]
        note = f" ({c['note']})" if c.get("note") else ""
        lines.append(f"- Fig. 4(a): {c['claim']}: paper {c['paper']}, ours {ours}{note} → **{verdict}**")
    for p in doc["paired"].values():
        lines.append(
            f"- Fig. 4(a): median test NSE difference {p['difference']}: {p['median']:+.4f} "
            f"[95% CI {p['lo']:+.4f}, {p['hi']:+.4f}], Wilcoxon p = {p['wilcoxon_p']:.3g} (n = {p['n']})"
        )
    return lines


def fig4c_claims(out: Path) -> list[str]:
    """The paper's Fig. 4(c) finding (best closed loop: M2, linear α, c1 = 100) against our medians."""
    f = out / "fig4c_fig5" / "results.json"
    if not f.is_file():
        return []
    doc = json.loads(f.read_text())
    block = doc.get("overall", {})
    meds = {k.split("/", 1)[1]: v["nse_task_nominal_median"] for k, v in block.items() if k.startswith("all/")}
    if not meds:
        return []
    best = min(meds, key=lambda m: meds[m] if meds[m] is not None else float("inf"))
    agree = "agree" if best == "m2_linear:c1=100" else "DISAGREE"
    listed = ", ".join(f"{m} {v:.3g}" if v is not None else f"{m} inf" for m, v in meds.items())
    lines = [
        f"- Fig. 4(c): lowest median closed-loop nominal NSE is M2 linear α with c1 = 100: ours {best} "
        f"({listed}) → **{agree}**"
    ]
    paper = dict(zip(CLOSED_LOOP_METHODS, (4, 2, 1, 0, 5)))  # the paper's Fig. 4(c) caption, same order
    nse = [(r["method"], r["scenarios"].get("nominal", {}).get("nse_task_median")) for r in doc.get("records", [])]
    ours = {m: sum(v is None or v > 1 for k, v in nse if k == m) for m in dict.fromkeys(k for k, _ in nse)}
    lines.append(
        "- Fig. 4(c): clipped outliers (nominal NSE > 1 or failed), paper / ours: "
        + ", ".join(f"{m} {paper.get(m, '-')} / {n} of {sum(k == m for k, _ in nse)}" for m, n in ours.items())
    )
    for m, c in doc.get("paired_vs_bc", {}).items():
        sig = "excludes 0" if c["ci_excludes_zero"] else "includes 0: not significant"
        lines.append(
            f"- Fig. 4(c): paired nominal NSE difference {m} − bc: {c['median']:+.3g} [95% CI {c['lo']:+.3g}, "
            f"{c['hi']:+.3g}] ({sig}), Wilcoxon p = {c['wilcoxon_p']:.3g} (n = {c['n']})"
        )
    return lines


def fig6_claims(out: Path) -> list[str]:
    """The paper's Fig. 6 finding (ours scales better than PGD: smaller log-log slope)."""
    f = out / "fig6" / "results.json"
    if not f.is_file():
        return []
    s = json.loads(f.read_text())["summary"]
    ours, pgd = s["fits"].get("ours", {}).get("slope"), s["fits"].get("pgd", {}).get("slope")
    if ours is None or pgd is None:
        return ["- Fig. 6: slopes not available for both methods (see the fig6 section)"]
    ratio = s.get("speed_ratio_at_largest_n")
    tail = f"; PGD / ours time at n = {s['largest_n_both_converged']}: {ratio:.2f}" if ratio is not None else ""
    return [
        f"- Fig. 6: ours scales better than PGD (smaller log-log slope): ours {ours:.2f} vs PGD {pgd:.2f}{tail} "
        f"→ **{'agree' if ours < pgd else 'DISAGREE'}**"
    ]


def claims_section(out: Path) -> str:
    """The paper's claims next to ours, from whichever steps have run."""
    lines = fig4ab_claims(out) + fig4c_claims(out) + fig6_claims(out)
    if not lines:
        return ""
    return "\n".join(["## The paper's claims vs ours", "", *lines, ""])


def write_report(out: Path, steps: dict[str, Step], meta: dict) -> Path:
    head = [
        f"# Reproducing Fan et al., Learning Stable Koopman Embeddings — {meta['mode']} run",
        "",
        f"Generated {meta['utc']} by `{meta['command']}`; this invocation took {meta['wall_s']:.1f} s. "
        "Timings are wall clock on possibly shared cores (noisy).",
        "",
    ]
    body = [claims_section(out)] + [step_section(s, out) for s in steps.values()]
    text = "\n".join(head + body).rstrip() + "\n"
    return atomic_write_bytes(out / "REPORT.md", text.encode())


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        names = selected_steps(args.only)
        if args.m1_epochs is not None and args.m1_epochs < 1:
            raise ConfigError(f"--m1-epochs must be >= 1, got {args.m1_epochs}")
    except ArmImitationError as exc:
        print(f"reproduce_paper: error: {exc}", file=sys.stderr)
        return 2
    out = args.out or ROOT / ("results/paper_quick" if args.quick else "results/paper")  # default: in the repo
    out = Path(os.path.abspath(out))
    steps, t0, failed = plan(out, args.quick, args.m1_epochs), time.perf_counter(), []
    for name in names:
        print(f"[reproduce] step {name}: start", flush=True)
        entries = run_step(steps[name], out, args.force)
        failed += [name] if any(e["status"] == "failed" for e in entries) else []
        print(f"[reproduce] step {name}: {'FAILED' if name in failed else 'finished'}", flush=True)
    words = ["tools/reproduce_paper", *(sys.argv[1:] if argv is None else argv)]
    report = write_report(
        out,
        steps,
        {
            "mode": "quick" if args.quick else "full",
            "command": shlex.join(words),
            "utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "wall_s": time.perf_counter() - t0,
        },
    )
    print(f"[reproduce] wrote {_display(report)}" + (f"; failed steps: {failed}" if failed else ""), flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    os.environ.setdefault("RERUN_TELEMETRY_ENABLED", "false")
    sys.exit(main())
