"""REPORT.md of the paper's reproduction: each step's tables and figures, the paper's claims vs ours."""

from __future__ import annotations

import json
from pathlib import Path

from arm_imitation.atomic import atomic_write_bytes
from arm_imitation.paper.reproduce.steps import CLOSED_LOOP_METHODS, Step, command_line, read_log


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
    agree = "agree" if best == CLOSED_LOOP_METHODS[2] else "DISAGREE"  # M2 linear α with c1 = 100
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
            f"- Fig. 4(c): paired nominal NSE difference {m} − {CLOSED_LOOP_METHODS[-1]}: {c['median']:+.3g} "
            f"[95% CI {c['lo']:+.3g}, {c['hi']:+.3g}] ({sig}), Wilcoxon p = {c['wilcoxon_p']:.3g} (n = {c['n']})"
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
