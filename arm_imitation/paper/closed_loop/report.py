"""The closed-loop study's report: per-job table, overall medians with CIs, paired comparison against BC.

Writes OUT/results.json (one record per job, the overall block and the paired comparison) and
OUT/table.md. Failures count as NSE = inf. Besides the scores, the tables carry the evaluation's
diagnostics: the model's own closed-loop NSE (M2) and the plant's NSE against the model, the
mismatch rollouts that end within the tolerance of where the expert settles, the failure classes
of the rollouts that did not converge, the certificate's plant section, and the expert row.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from arm_imitation.atomic import atomic_write_bytes, atomic_write_json
from arm_imitation.eval.scoring import bootstrap_median_ci
from arm_imitation.eval.stats import paired_comparison
from arm_imitation.paper.closed_loop.study import StudyConfig
from arm_imitation.paper.closed_loop.summary import with_handover_rows


def nominal_nse(rec: dict, metric: str = "nse_task") -> float:
    v = rec["scenarios"].get("nominal", {}).get(f"{metric}_median")
    return np.inf if v is None else float(v)


def _fmt(x: float) -> str:
    return "inf" if not np.isfinite(x) else f"{x:.3g}"


def _median_of(rs: list[dict], key: str, scenario: str = "nominal") -> str:
    vals = [r["scenarios"].get(scenario, {}).get(key) for r in rs]
    if all(v is None for v in vals):
        return "-"
    return _fmt(float(np.median([np.inf if v is None else v for v in vals])))


def _failures(rs: list[dict]) -> str:
    """Failure classes of the rollouts that did not converge, summed over jobs and scenarios (and,
    for the handover supervisor's rows, how many rollouts it handed to the goal regulator)."""
    total: dict[str, int] = {}
    for r in rs:
        for per in r["scenarios"].values():
            for k, v in (per.get("failure_classes") or {}).items():
                if k != "converged" and v:
                    total[k] = total.get(k, 0) + v
    text = ", ".join(f"{k} {v}" for k, v in sorted(total.items())) or "-"
    pers = [per for r in rs for per in r["scenarios"].values() if per.get("handovers") is not None]
    return f"{text}; handed over {sum(p['handovers'] for p in pers)}/{sum(p['n'] for p in pers)}" if pers else text


def _vs_expert(rs: list[dict]) -> str:
    mis = [r["scenarios"].get("mismatch", {}) for r in rs]
    if not any("within_tol_of_expert" in m for m in mis):
        return "-"
    return f"{sum(m.get('within_tol_of_expert', 0) for m in mis)}/{sum(m.get('n', 0) for m in mis)}"


def _plant_cert(rs: list[dict]) -> str:
    certs = [r.get("plant_certificate") for r in rs if (r.get("plant_certificate") or {}).get("passed") is not None]
    if not certs:
        return "-"
    frac = np.median([c["decrease_fraction"] for c in certs])
    return f"{frac:.2f} ({sum(bool(c['passed']) for c in certs)}/{len(certs)})"


def _demo_V(rs: list[dict]) -> str:
    """Median over the runs' held-out demos of V's largest rise along the recorded demo (% of V_0), and
    how many demos V falls along within the scoring's tolerance."""
    from arm_imitation.eval.scoring import Criteria

    rises = [d["max_rel_increase"] for r in rs for d in (r.get("plant_certificate") or {}).get("demo_V") or []]
    if not rises:
        return "-"
    ok = sum(x is not None and x <= Criteria().lyapunov_rtol for x in rises)
    return f"{100 * np.median([np.inf if x is None else x for x in rises]):.2g} % ({ok}/{len(rises)})"


def diagnostic_cells(rs: list[dict]) -> list[str]:
    """model CL nse, plant vs model nse, mismatch within tol of the expert, failure classes, plant cert,
    V along the demos."""
    return [
        _median_of(rs, "model_nse_state_median"),
        _median_of(rs, "model_vs_plant_nse_state_median"),
        _vs_expert(rs),
        _failures(rs),
        _plant_cert(rs),
        _demo_V(rs),
    ]


DIAGNOSTIC_HEAD = [
    "model CL nse",
    "plant vs model nse",
    "mismatch ≈ expert",
    "failure classes",
    "plant cert (pass)",
    "V rise along demo (monotone)",
]


def _monotone(rs: list[dict], scenarios: tuple[str, ...], which: str) -> str:
    """'k/n' rollouts along which V is monotone, summed over jobs and scenarios (``which`` "": of all
    judged rollouts; "_converged": of the converged ones); "-" when none was judged."""
    per = [r["scenarios"][s] for r in rs for s in scenarios]
    k, n = (sum(p.get(f"lyapunov_{key}{which}") or 0 for p in per) for key in ("monotone", "checked"))
    return f"{k}/{n}" if any(p.get(f"lyapunov_checked{which}") is not None for p in per) else "-"


def table_md(records: list[dict], scenarios: tuple[str, ...]) -> str:
    """Per shape × variant × method row: nominal median nse_task, converged k/n per scenario, plant ρ,
    the diagnostics (:func:`diagnostic_cells`) and the training cost."""
    head = (
        ["shape", "variant", "method", "nominal nse_task"]
        + [f"{s} conv" for s in scenarios]
        + ["V monotone", "V monotone (converged)", "plant ρ (pass)", "ρ(A_CL)"]
        + DIAGNOSTIC_HEAD
        + ["train s", "ms/it (whole fit)"]
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["shape"], r["variant"], r["method"]), []).append(r)
    for (shape, variant, method), rs in groups.items():
        cells = [shape, variant, method, _fmt(float(np.median([nominal_nse(r) for r in rs])))]
        for s in scenarios:
            cells.append(f"{sum(r['scenarios'][s]['converged'] for r in rs)}/{sum(r['scenarios'][s]['n'] for r in rs)}")
        cells += [_monotone(rs, scenarios, ""), _monotone(rs, scenarios, "_converged")]
        rho = [r["plant_check"]["rho_plant"] for r in rs]
        cells.append(
            "n/a" if None in rho else f"{np.median(rho):.4f} ({sum(r['plant_check']['passed'] for r in rs)}/{len(rs)})"
        )
        rm = [r["plant_check"]["rho_model"] for r in rs]
        cells.append("-" if None in rm else f"{np.median(rm):.4f}")
        cells += diagnostic_cells(rs)
        cells.append(f"{sum(r['train_s'] for r in rs):.0f}")
        its = [1e3 * r["train_s"] / r["iterations"] for r in rs if r.get("iterations")]
        cells.append(f"{np.median(its):.1f}" if its else "-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def overall(records: list[dict], scenarios: tuple[str, ...]) -> dict:
    """Per (variant, method) and per method over all variants: median nominal nse_task [95 % CI], counts."""
    out = {}
    keys = sorted({(r["variant"], r["method"]) for r in records}) + sorted({("all", r["method"]) for r in records})
    for variant, method in keys:
        rs = [r for r in records if r["method"] == method and variant in ("all", r["variant"])]
        med, lo, hi = bootstrap_median_ci([nominal_nse(r) for r in rs])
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
            "v_monotone": {"all": _monotone(rs, scenarios, ""), "converged": _monotone(rs, scenarios, "_converged")},
            "diagnostics": dict(zip(DIAGNOSTIC_HEAD, diagnostic_cells(rs))),
            "train_s_median": float(np.median([r["train_s"] for r in rs])),
        }
    return out


def paired_vs(records: list[dict], reference: str = "bc") -> dict:
    """Per method ≠ reference: paired (shape, variant, seed, fold) nominal-NSE differences method − reference
    (median, 95 % bootstrap CI, Wilcoxon p; a failure counts as inf, both failing as a tie). {} if the
    reference did not run."""
    key = lambda r: (r["shape"], r["variant"], r["seed"], r["fold"])  # noqa: E731
    ref = {key(r): nominal_nse(r) for r in records if r["method"] == reference}
    out = {}
    for method in dict.fromkeys(r["method"] for r in records if r["method"] != reference):
        pairs = [(nominal_nse(r), ref[key(r)]) for r in records if r["method"] == method and key(r) in ref]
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


def expert_md(records: list[dict], scenarios: tuple[str, ...]) -> str:
    """The expert row per shape × variant: nominal nse_task, converged k/n per scenario, and where it
    ends under mismatch (median distance from the goal, mm)."""
    head = ["shape", "variant", "nominal nse_task"] + [f"{s} conv" for s in scenarios] + ["mismatch final mm"]
    lines, seen = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)], set()
    for r in records:
        e, key = r.get("expert"), (r["shape"], r["variant"])
        if not e or key in seen:
            continue
        seen.add(key)
        cells = [*key, _fmt(np.inf if e["nominal"]["nse_task_median"] is None else e["nominal"]["nse_task_median"])]
        cells += [f"{e[s]['converged']}/{e[s]['n']}" if s in e else "-" for s in scenarios]
        final = e.get("mismatch", {}).get("final_dist_mm_median")
        cells.append("-" if final is None else f"{final:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) if seen else "No expert row in these records."


def overall_md(block: dict, scenarios: tuple[str, ...]) -> str:
    head = (
        ["variant/method", "jobs", "median nominal nse_task [95% CI]"]
        + [f"{s} conv" for s in scenarios]
        + ["plant pass", "V monotone", "V monotone (converged)"]
        + DIAGNOSTIC_HEAD
        + ["median train s"]
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k, b in block.items():
        lo, hi = b["ci95"]
        cells = [k, str(b["n_jobs"]), f"{_fmt(b['nse_task_nominal_median'])} [{_fmt(lo)}, {_fmt(hi)}]"]
        cells += [f"{c}/{n}" for c, n in (b["converged"][s] for s in scenarios)]
        cells += ["{}/{}".format(*b["plant_passed"]), *b["v_monotone"].values()]
        cells += [b["diagnostics"][h] for h in DIAGNOSTIC_HEAD] + [f"{b['train_s_median']:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def bc_labels(cfg: StudyConfig) -> list[str]:
    """Labels of the study's behavioural-cloning methods (the references of the paired comparisons)."""
    from arm_imitation.learn.policies import preset

    return [m.label for m in cfg.methods if {**preset(m.name), **dict(m.options)}.get("method") == "bc"]


def paired_sections(paired: dict[str, dict]) -> str:
    if not paired:
        return "BC not in this run."
    return "\n\n".join(f"Against `{ref}`:\n\n{paired_md(block, ref)}" for ref, block in paired.items())


def write_report(out: Path, records: list[dict], cfg: StudyConfig, meta: dict) -> dict:
    """results.json (records, the overall block, ``paired``: reference -> method -> paired comparison,
    and ``paired_vs_bc``: the first BC reference's block) and table.md in ``out``."""
    n_jobs, records = len(records), with_handover_rows(records)
    block = overall(records, cfg.scenarios)
    paired = {ref: p for ref in bc_labels(cfg) if (p := paired_vs(records, ref))}
    first = next(iter(paired.values()), {})
    doc = {"meta": meta, "records": records, "overall": block, "paired": paired, "paired_vs_bc": first}
    atomic_write_json(out / "results.json", doc)
    text = (
        f"# Closed-loop study\n\ncommand: `{meta['command']}`\n\nwall time {meta['wall_s']:.0f} s, "
        f"{n_jobs} jobs\n\n## Per shape × variant × method (median over seeds/folds; counts summed)\n\n"
        f"{table_md(records, cfg.scenarios)}\n\n## Overall (median over shapes × seeds × folds, 95% bootstrap CI;"
        f" failures count as inf)\n\n{overall_md(block, cfg.scenarios)}\n\n## Paired against BC (same shape, variant,"
        f" seed, fold; nominal nse_task)\n\n{paired_sections(paired)}\n"
        f"\n## The expert row (the recording's expert through the same scenarios)\n\n"
        f"{expert_md(records, cfg.scenarios)}\n"
    )
    atomic_write_bytes(out / "table.md", text.encode())
    return block
