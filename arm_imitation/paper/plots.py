"""Figures for the M1 LASA benchmark: Fig. 4(a)/(b)-style NSE boxplots and Fig. 3-style rollouts.

Each function renders to PNG bytes (headless Agg backend); callers write them atomically.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def nse_boxplots(records_by_method: Mapping[str, Sequence[dict]], clip: float = 1.0, title: str = "") -> bytes:
    """Two panels like the paper's Fig. 4: (a) test NSE and (b) training NSE per method.

    Values above ``clip`` are drawn at ``clip`` (outliers clipped for visibility); each method's
    label states how many fits had NSE > clip. records: dicts with "nse" and "train_nse".
    """
    fig, axes = plt.subplots(1, 2, figsize=(9, 4), layout="constrained")
    names = list(records_by_method)
    for ax, key, label in zip(axes, ("nse", "train_nse"), ("(a) test NSE", "(b) training NSE")):
        data = [np.array([r[key] for r in records_by_method[m]]) for m in names]
        ax.boxplot([np.minimum(d, clip) for d in data], showfliers=True)
        ax.set_xticks(
            range(1, len(names) + 1),
            [f"{m.upper()}\n(n={d.size}, >{clip:g}: {(d > clip).sum()})" for m, d in zip(names, data)],
        )
        ax.set_yscale("log")
        ax.set_ylabel("NSE")
        ax.set_title(label)
        ax.grid(True, axis="y", alpha=0.3)
    if title:
        fig.suptitle(title)
    return _png(fig)


def rollout_panels(panels: Sequence[dict], ncols: int = 3) -> bytes:
    """Fig. 3-style grid, one panel per fit: held-out demo (black), the model from its start (red
    dashed), rollouts from the perturbed starts (red dotted), start square and goal (★).

    panel: {"title", "test" (T, 4), "pred" (T', 4), "perturbed" (B, T', 4)} in mm / mm/s.
    """
    ncols = max(1, min(ncols, len(panels)))
    nrows = int(np.ceil(len(panels) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4 * ncols, 3.6 * nrows), squeeze=False, layout="constrained")
    for ax, p in zip(axes.ravel(), panels):
        for traj in p["perturbed"]:
            ax.plot(traj[:, 0], traj[:, 1], ":", color="tab:red", lw=1.0)
        starts = p["perturbed"][:, 0, :2]
        ax.plot(starts[:, 0], starts[:, 1], ".", color="tab:red", ms=4)
        lo, hi = starts.min(0), starts.max(0)
        ax.add_patch(plt.Rectangle(lo, *(hi - lo), fill=False, ls="--", color="0.5", lw=0.8))
        ax.plot(p["test"][:, 0], p["test"][:, 1], "-", color="k", lw=1.8, label="held-out demo")
        ax.plot(p["pred"][:, 0], p["pred"][:, 1], "--", color="tab:red", lw=1.4, label="SKEL from demo start")
        ax.plot([0], [0], "*", color="k", ms=12)
        ax.set_title(p["title"], fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
    for ax in axes.ravel()[len(panels) :]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7, loc="best")
    return _png(fig)
