"""Rollout scores in the Rerun log: a markdown table per policy and ``AnyValues`` per rollout."""

from __future__ import annotations

import json

import numpy as np
import rerun as rr

from arm_imitation.viz.layout import safe_part

_SCALAR_TYPES = (bool, int, float, str, np.floating, np.integer, np.bool_)


def scores_markdown(policy_label: str, rows: list[tuple[str, dict]]) -> str:
    """Markdown table of the scalar scores (numbers, bools, strings), one row per (rollout name, scores)."""
    keys: list[str] = []
    for _, score in rows:
        keys += [k for k, v in score.items() if k not in keys and k != "name" and isinstance(v, _SCALAR_TYPES)]

    def cell(v) -> str:
        if isinstance(v, (float, np.floating)):
            return f"{float(v):.4g}"
        return "" if v is None else str(v)

    lines = [f"## {policy_label}", "", "| rollout | " + " | ".join(keys) + " |", "|" + "---|" * (len(keys) + 1)]
    lines += ["| " + " | ".join([name] + [cell(s.get(k)) for k in keys]) + " |" for name, s in rows]
    return "\n".join(lines)


def any_values(score: dict) -> rr.AnyValues:
    """Scores as AnyValues: numbers/bools/strings as-is, anything else as JSON text."""
    items = {}
    for key, value in score.items():
        if isinstance(value, _SCALAR_TYPES):
            items[safe_part(key)] = value
        else:
            items[safe_part(key)] = json.dumps(value, default=str)
    return rr.AnyValues(**items)
