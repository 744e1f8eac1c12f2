"""Entity paths and the viewer blueprint of the Rerun rollout log.

Layout of one recording (``R`` = ``/rollouts/<policy_label>/<rollout name>``):

- ``/``: static ``ViewCoordinates`` (up = against the model's gravity: y for the vertical board)
- ``R/arm/<body>``: ``Transform3D`` world pose per step (static once for bodies welded to the world);
  ``R/arm/<body>/<kind>``: static geometry in the body frame (capsules, cylinders, boxes, ellipsoids)
- ``R/ee_trace``: line segment per step (the trace so far with the 3D view's time range)
- ``R/ee_path``: the whole end-effector path, logged at the last step
- ``R/demo`` (static line), ``R/goal`` (static point)
- ``R/torque``: 6 series per step, N·m: tau shoulder, tau elbow, +/- shoulder limit, +/- elbow limit
- ``R/joints/q`` rad, ``R/joints/qd`` rad/s, ``R/lyapunov/value`` and ``R/lyapunov/log10`` of zᵀPz
- ``R/scores`` (static ``AnyValues``) and ``/scores/<policy_label>`` (markdown table)
"""

from __future__ import annotations

import re

import rerun as rr
import rerun.blueprint as rrb

ROOT = "/rollouts"
SCORES_ROOT = "/scores"
_UNSAFE = re.compile(r"[^A-Za-z0-9_\-.]+")


def safe_part(name: str) -> str:
    """One entity-path part: characters other than letters, digits, ``_-.`` become ``_``."""
    part = _UNSAFE.sub("_", str(name)).strip("_")
    return part or "_"


def safe_path(name: str) -> str:
    """A ``/``-separated name (e.g. ``"nominal/demo_3"``) with each part made safe."""
    return "/".join(safe_part(p) for p in str(name).split("/") if p) or "_"


def rollout_root(policy_label: str, name: str) -> str:
    """Entity subtree of one rollout: ``/rollouts/<label>/<name>``."""
    return f"{ROOT}/{safe_part(policy_label)}/{safe_path(name)}"


def scores_path(policy_label: str) -> str:
    """Entity of the markdown score table of one policy."""
    return f"{SCORES_ROOT}/{safe_part(policy_label)}"


JOINT_RGB = [[40, 110, 220], [235, 140, 30]]  # shoulder blue, elbow orange
LIMIT_RGB = [[150, 180, 235], [150, 180, 235], [245, 200, 150], [245, 200, 150]]
TORQUE_SERIES = ("tau shoulder", "tau elbow", "+limit shoulder", "-limit shoulder", "+limit elbow", "-limit elbow")


def build_blueprint(roots: list[str], labels: list[str]) -> rrb.Blueprint:
    """3D view of every rollout (trace = everything up to the time cursor) + time-series panels.

    Series names/colours are view defaults (shoulder blue, elbow orange, limits pale), so they cost
    nothing per rollout; rollouts are told apart by entity path (hover) and by their 3D trace colour.

    Args:
        roots: rollout subtrees (from :func:`rollout_root`) to include in the time-series views.
        labels: policy labels, for the score tables.
    """
    trail = rrb.VisibleTimeRange(
        "sim_time", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
    )
    arm = rrb.Spatial3DView(name="arm (trace up to cursor)", origin="/", contents=[f"{ROOT}/**"], time_ranges=trail)

    def series(name: str, leaf: str, names, colors=None) -> rrb.TimeSeriesView:
        style = rr.SeriesLines(names=list(names), colors=colors)
        return rrb.TimeSeriesView(name=name, origin="/", contents=[f"{r}/{leaf}" for r in roots], defaults=[style])

    joints = ("shoulder", "elbow")
    torque = series("torque vs limits [N·m]", "torque", TORQUE_SERIES, JOINT_RGB + LIMIT_RGB)
    q = series("joint angles q [rad]", "joints/q", [f"q {j}" for j in joints], JOINT_RGB)
    qd = series("joint rates qd [rad/s]", "joints/qd", [f"qd {j}" for j in joints], JOINT_RGB)
    lyapunov = rrb.Tabs(
        series("Lyapunov zᵀPz", "lyapunov/value", ["zᵀPz"]), series("log10 zᵀPz", "lyapunov/log10", ["log10 zᵀPz"])
    )
    scores = (
        rrb.Tabs(*[rrb.TextDocumentView(name=f"scores {label}", origin=scores_path(label)) for label in labels])
        if labels
        else rrb.TextDocumentView(name="scores", origin=SCORES_ROOT)
    )
    right = rrb.Vertical(torque, rrb.Tabs(q, qd), lyapunov, scores, row_shares=[3, 2, 2, 2])
    return rrb.Blueprint(
        rrb.Horizontal(arm, right, column_shares=[3, 2]), rrb.TimePanel(timeline="sim_time"), collapse_panels=False
    )
