"""The pipeline's pictures (PNG bytes, matplotlib's headless Agg backend, imported only when drawing).

* :func:`loss_curves`: ``train-policy``'s loss terms against the iteration (log scale).
* :func:`trajectories`: ``rollout-policy``'s end-effector paths, one panel per (policy, scenario):
  the held-out demos (black), every rollout (colour), starts (dots) and the goal (star), as the
  paper's Fig. 5 shows the closed loop.
* :func:`score_boxplots`: one panel per scenario, a box per policy of a score (default ``nse_task``,
  log scale); failed rollouts (no score) are drawn at the top of the panel and counted in the label.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return buf.getvalue()


def loss_curves(history: Sequence[Mapping[str, float]], title: str = "") -> bytes:
    """Every loss term of ``history`` (rows {"step": k, term: value, ...}) against k."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4), layout="constrained")
    steps = np.array([row["step"] for row in history], dtype=float)
    terms = [k for k in (history[0] if history else {}) if k != "step"]
    for term in sorted(terms, key=lambda k: k != "total"):
        values = np.array([row.get(term, np.nan) for row in history], dtype=float)
        if np.any(values > 0):
            ax.plot(steps, np.where(values > 0, values, np.nan), lw=2.2 if term == "total" else 1.2, label=term)
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss (normalised units)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "training loss")
    return _png(fig)


def trajectories(panels: Mapping[tuple[str, str], Mapping], goal_xy: Sequence[float]) -> bytes:
    """Grid of end-effector paths; ``panels[(policy, scenario)] = {"demos": [(T, 2) m], "rollouts":
    [(T', 2) m]}`` (NaN rows, a failed rollout's tail, are skipped)."""
    plt = _pyplot()
    policies = list(dict.fromkeys(p for p, _ in panels))
    scenarios = list(dict.fromkeys(s for _, s in panels))
    fig, axes = plt.subplots(
        len(policies), len(scenarios), figsize=(3.2 * len(scenarios), 3.0 * len(policies)), squeeze=False
    )
    colors = plt.get_cmap("tab10").colors
    for i, policy in enumerate(policies):
        for j, scenario in enumerate(scenarios):
            ax, panel = axes[i, j], panels.get((policy, scenario), {"demos": [], "rollouts": []})
            for path in panel["rollouts"]:
                path = np.asarray(path)[np.isfinite(path).all(axis=1)] * 1e3
                if len(path):
                    ax.plot(path[:, 0], path[:, 1], color=colors[i % len(colors)], lw=0.8, alpha=0.6)
                    ax.plot(path[0, 0], path[0, 1], ".", color=colors[i % len(colors)], ms=3)
            for demo in panel["demos"]:
                ax.plot(1e3 * demo[:, 0], 1e3 * demo[:, 1], color="k", lw=1.6)
            ax.plot(1e3 * goal_xy[0], 1e3 * goal_xy[1], "*", color="k", ms=10)
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"{policy} · {scenario} ({len(panel['rollouts'])})", fontsize=9)
            ax.set_xlabel("x (mm)", fontsize=8)
            ax.set_ylabel("y (mm)", fontsize=8)
            ax.tick_params(labelsize=7)
    fig.tight_layout()
    return _png(fig)


def score_boxplots(scores: Mapping[str, Mapping[str, Sequence[float | None]]], key: str = "nse_task") -> bytes:
    """``scores[scenario][policy]`` = the score ``key`` of each rollout (None for a failed one)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(scores), figsize=(3.2 * len(scores), 3.6), squeeze=False, layout="constrained")
    for ax, (scenario, by_policy) in zip(axes[0], scores.items()):
        names = list(by_policy)
        values = [np.array([np.inf if v is None else v for v in by_policy[p]], dtype=float) for p in names]
        finite = np.concatenate([v[np.isfinite(v)] for v in values] or [np.ones(1)])
        top = float(finite.max() if finite.size else 1.0) * 2.0
        ax.boxplot([np.minimum(v, top) for v in values], showfliers=True)
        ax.set_xticks(
            range(1, len(names) + 1),
            [f"{p}\n(n={v.size}, failed {int((~np.isfinite(v)).sum())})" for p, v in zip(names, values)],
            fontsize=7,
        )
        ax.set_yscale("log")
        ax.set_title(scenario, fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0, 0].set_ylabel(key)
    return _png(fig)


def evaluation_figures(metrics: Mapping, results: Sequence[tuple]) -> dict[str, bytes]:
    """``rollout-policy``'s pictures: {"trajectories.png", "scores.png"} from its metrics and the
    (label, demo case, RolloutResult, goal) of every batch (``evaluate_runs(..., results=...)``)."""
    panels: dict[tuple[str, str], dict] = {}
    for label, case, res, _ in results:
        for i, scenario in enumerate(res.scenario):
            panel = panels.setdefault((label, scenario), {"demos": [], "rollouts": [], "_seen": set()})
            if case.index not in panel["_seen"]:
                panel["_seen"].add(case.index)
                panel["demos"].append(case.ee)
            panel["rollouts"].append(res.ee[i])
    scores = {
        scenario: {p: [r.get("nse_task") for r in recs if r["label"] == p] for p in metrics["policies"]}
        for scenario, recs in metrics["scenarios"].items()
    }
    goal = results[0][3] if results else np.zeros(2)
    return {"trajectories.png": trajectories(panels, goal), "scores.png": score_boxplots(scores)}
