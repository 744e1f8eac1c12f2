"""The steps of the paper's reproduction: one subprocess command per tool run, skipped when done.

Steps, in order (each runs package modules as subprocesses with this Python, into OUT/<step>/):
  fig4ab      the M1 LASA benchmark for skel, lkis and soc (26 shapes × 7 folds; --quick: 2 × 2),
              then the paired comparison (the paper's claims)
  fig3        SKEL vs LKIS from perturbed starts, 4 shapes (--quick: 1)
  fig4c_fig5  the closed-loop study: M2 linear α (c1 = 1, 10, 100), M2 coupling α (c1 = 100) and BC
              on the MuJoCo arm, vertical variant, shapes Angle CShape Sine WShape, folds 0 3 6, seed 0
              (a stated subset of the 26-shape LOOCV; --quick: the study's quick mode)
  fig6        the scalability study (n = 4 … 64; --quick: 4, 8, 16)
A command is skipped when its output (results.json / comparison.json) exists, unless forced.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from arm_imitation.atomic import atomic_write_json

ROOT = Path(__file__).resolve().parents[3]

STEPS = ("fig4ab", "fig3", "fig4c_fig5", "fig6")
CLOSED_LOOP_METHODS = (  # the paper's training (policies.PAPER_RECIPE)
    "m2_linear_paper",
    "m2_linear_paper:c1=10",
    "m2_linear_paper:c1=100",
    "m2_paper:c1=100",
    "bc_paper",
)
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


def _display(path: Path) -> str:
    """``path`` relative to the repository root when inside it (commands are run from the root)."""
    path = Path(os.path.abspath(path))  # no symlink resolution: keep .venv/bin/python as invoked
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def fig4ab_step(out: Path, quick: bool, epochs: int | None, ray: tuple[str, ...] = ()) -> Step:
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
                    *ray,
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


def fig4c_step(out: Path, quick: bool, ray: tuple[str, ...] = ("--workers", "2")) -> Step:
    d = out / "fig4c_fig5"
    argv = (
        "-m",
        "arm_imitation.paper.closed_loop.run",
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
        *ray,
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


def plan(out: Path, quick: bool, epochs: int | None = None, address: str | None = None) -> dict[str, Step]:
    """Every step's commands for output folder ``out``; ``address``: the Ray cluster the sweeps of the
    fig4ab and fig4c_fig5 steps run on (default a local Ray with 2 workers; Fig. 6 measures time
    per method and always runs alone in its process)."""
    ray = ("--address", address) if address else ("--workers", "2")
    return {
        "fig4ab": fig4ab_step(out, quick, epochs, ray),
        "fig3": fig3_step(out, quick, epochs),
        "fig4c_fig5": fig4c_step(out, quick, ray),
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
