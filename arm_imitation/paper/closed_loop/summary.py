"""A closed-loop study job's record from its evaluation's metrics.json: per-scenario counts and
medians with the evaluation's diagnostics, the plant check, the certificate's plant section and the
expert row."""

from __future__ import annotations

DIAGNOSTIC_KEYS = (
    "failure_classes",
    "model_nse_state_median",
    "model_nse_task_median",
    "model_vs_plant_nse_state_median",
    "end_vs_expert_mm_median",
    "within_tol_of_expert",
    "final_dist_mm_median",
)
"""Aggregate fields of the evaluation's diagnostics carried into a job's record (where present)."""
LYAPUNOV_KEYS = ("lyapunov_monotone", "lyapunov_checked", "lyapunov_monotone_converged", "lyapunov_checked_converged")
"""Counts of rollouts along which V = zᵀPz is monotone, of all judged and of the converged ones."""
CERTIFICATE_KEYS = (
    "decrease_fraction",
    "worst_ratio",
    "median_ratio",
    "model_median_ratio",
    "by_radius",
    "roa",
    "demo_V",
)


def _scenario_summary(a: dict) -> dict:
    keys = ("n", "converged", "diverged", "nse_task_median", "nse_state_median")
    out = {k: a[k] for k in keys}
    out.update({k: a.get(k) for k in LYAPUNOV_KEYS})
    out.update({k: a[k] for k in DIAGNOSTIC_KEYS if k in a})
    return out


def _expert_summary(metrics: dict) -> dict | None:
    expert = metrics.get("expert")
    if not expert or not expert["policies"]:
        return None
    label = expert["policies"][0]
    keys = ("n", "converged", "nse_task_median", "final_dist_mm_median")
    return {s: {k: per[label].get(k) for k in keys} for s, per in expert["aggregate"].items() if label in per}


def _handover_summary(metrics: dict, label: str) -> dict | None:
    """The per-scenario summary of the run's rollouts under the handover supervisor, with the count of
    rollouts handed over (None when the evaluation had none)."""
    from arm_imitation.learn.handover import handover_label

    key = handover_label(label)
    if key not in metrics["policies"]:
        return None
    agg = metrics["aggregate"]
    return {s: {**_scenario_summary(per[key]), "handovers": per[key].get("handovers")} for s, per in agg.items()}


def with_handover_rows(records: list[dict]) -> list[dict]:
    """``records`` with, after each job that has a handover summary, a record of its own for it
    (method ``<method>+handover``, its scenarios; plant check and certificate are the policy's)."""
    out = []
    for r in records:
        out.append(r)
        if r.get("handover"):
            out.append({**r, "method": f"{r['method']}+handover", "scenarios": r["handover"], "handover": None})
    return out


def summarize_metrics(metrics: dict) -> dict:
    """Per-scenario medians/counts (with the diagnostics), the plant check, the certificate's plant
    section, the expert row and the handover supervisor's rollouts of a single-run metrics.json dict."""
    label = metrics["policies"][0]
    out = {scen: _scenario_summary(per[label]) for scen, per in metrics["aggregate"].items()}
    check = next(iter(metrics["plant_check"].values()))
    cert = check.get("plant_certificate")
    return {
        "scenarios": out,
        "plant_check": {
            "rho_plant": check.get("rho_plant"),
            "rho_model": check.get("rho_model"),
            "passed": bool(check.get("passed")),
            "equilibrium_offset_mm": check.get("equilibrium_offset_mm"),
            "goal_stiffness": check.get("goal_stiffness"),
        },
        "plant_certificate": None
        if cert is None
        else {"passed": cert.get("passed"), **{k: cert.get(k) for k in CERTIFICATE_KEYS}},
        "expert": _expert_summary(metrics),
        "handover": _handover_summary(metrics, label),
        "rollout_s": metrics["timing"]["wall_time_s"],
        "strict_failure": metrics.get("strict_failure"),
    }
