"""Figures of the closed-loop study: Fig. 4(c) (nominal NSE per method) and Fig. 5 (paths from perturbed starts)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from arm_imitation.atomic import atomic_write_bytes
from arm_imitation.eval.scenarios import ScenarioConfig
from arm_imitation.paper.closed_loop.report import nominal_nse
from arm_imitation.paper.closed_loop.study import Job, StudyConfig


def _save_fig(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def fig4c(records: list[dict], methods: list[str], metric: str, path: Path) -> None:
    """Boxplot of per-job nominal NSE per method, clipped at 1; '+k' = k values > 1 (incl. failures)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(1.4 * len(methods) + 2, 3.5))
    data = [[nominal_nse(r, metric) for r in records if r["method"] == m] for m in methods]
    ax.boxplot([np.minimum(d, 1.0) for d in data], showfliers=True)
    ax.set_xticks(range(1, len(methods) + 1), methods, rotation=20)
    for i, d in enumerate(data, 1):
        ax.plot(i + np.linspace(-0.12, 0.12, len(d)), np.minimum(d, 1.0), ".", color="tab:blue", alpha=0.6)
        n_out = int(np.sum(np.asarray(d) > 1))
        ax.text(i, 1.04, f"{n_out} > 1", ha="center", fontsize=8)
    ax.set_ylim(0, 1.12)
    ax.set_ylabel(f"closed-loop nominal {metric} (clipped at 1)")
    ax.set_title(f"Fig. 4(c) equivalent: {len(records)} jobs")
    _save_fig(fig, path)
    plt.close(fig)


def fig5_methods(methods: tuple) -> list:
    """The methods Fig. 5 draws: the study's first M2 method and its first BC one (plain BC first),
    whichever of the two it has, else its first method."""
    m2 = [m for m in methods if m.name.startswith("m2")]
    bc = sorted((m for m in methods if m.name.startswith("bc")), key=lambda m: m.name != "bc")
    return (m2[:1] + bc[:1]) or list(methods[:1])


def fig5(work: Path, cfg: StudyConfig, shape: str, path: Path) -> None:
    """End-effector paths from perturbed starts (rollout.simulate) for the runs of ``shape`` of
    :func:`fig5_methods`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from arm_imitation.eval.evaluate import load_run
    from arm_imitation.eval.scenarios import build_batch
    from arm_imitation.sim.engine import EngineConfig, simulate

    picks = fig5_methods(cfg.methods)
    variant, seed, fold = cfg.variants[0], cfg.seeds[0], cfg.folds[0]
    fig, axes = plt.subplots(1, len(picks), figsize=(4.2 * len(picks), 4), squeeze=False)
    sc = ScenarioConfig(n_perturbed=max(cfg.scenario.n_perturbed, 1), seed=cfg.scenario.seed)
    for ax, m in zip(axes[0], picks):
        job = Job(shape, variant, m, seed, fold)
        lr = load_run(job.run_dir(work), work / "demos" / variant / shape)
        case = lr.cases[0]
        res = simulate(
            lr.plant,
            lr.policy,
            build_batch(lr.plant, case, ("perturbed",), sc, m.label),
            EngineConfig(threads=cfg.threads),
        )
        ax.plot(1e3 * case.ee[:, 0], 1e3 * case.ee[:, 1], "k--", lw=2, label=f"demo {case.index}")
        for i in range(res.ee.shape[0]):
            ax.plot(1e3 * res.ee[i, :, 0], 1e3 * res.ee[i, :, 1], lw=0.8, alpha=0.8)
            ax.plot(1e3 * res.ee[i, 0, 0], 1e3 * res.ee[i, 0, 1], "o", ms=2, color="tab:red")
        ax.plot(*(1e3 * lr.plant.goal_xy), "k*", ms=10, label="goal")
        ax.set_title(f"{m.label} on {shape}/{variant}")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7)
    _save_fig(fig, path)
    plt.close(fig)
