"""Per-shape summary of a `record-demos` run: tracking error, torque use, duration."""

from __future__ import annotations

import numpy as np

from arm_imitation.data.recorder import EpisodeStats


def summarize(rows: list[EpisodeStats]) -> list[dict]:
    """One dict per shape (in first-seen order). Tracking figures are over the clean demos:
    ``rms_mm`` / ``max_mm`` / ``final_mm`` = worst demo's RMS / peak / final error (mm); torque
    figures are over all episodes: ``peak_ratio`` = max |expert torque| / limit per joint,
    ``saturated`` = expert steps clipped, ``clipped`` = noisy steps clipped; ``duration_s`` = mean
    clean episode length (s)."""
    shapes = list(dict.fromkeys(r.shape for r in rows))
    table = []
    for shape in shapes:
        mine = [r for r in rows if r.shape == shape]
        clean = [r for r in mine if r.tag == "clean"]
        table.append(
            {
                "shape": shape,
                "files": len(mine),
                "demos": len(clean),
                "rms_mm": 1e3 * max(r.rms_error for r in clean),
                "max_mm": 1e3 * max(r.max_error for r in clean),
                "final_mm": 1e3 * max(r.final_error for r in clean),
                "peak_ratio": np.max([r.peak_ratio for r in mine], axis=0).tolist(),
                "saturated": sum(r.saturated_steps for r in mine),
                "clipped": sum(r.clipped_steps for r in mine),
                "duration_s": float(np.mean([r.duration for r in clean])),
            }
        )
    return table


def format_table(table: list[dict], limits: tuple[float, float]) -> str:
    """Fixed-width text table of :func:`summarize` output; ``limits`` (2,) N m for the header."""
    head = (
        f"{'shape':<17}{'files':>6}{'rms mm':>8}{'max mm':>8}{'final mm':>10}"
        f"{'|tau|/lim sh':>13}{'el':>6}{'sat':>5}{'clip':>6}{'dur s':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in table:
        lines.append(
            f"{r['shape']:<17}{r['files']:>6}{r['rms_mm']:>8.3f}{r['max_mm']:>8.3f}"
            f"{r['final_mm']:>10.4f}{r['peak_ratio'][0]:>13.2f}{r['peak_ratio'][1]:>6.2f}"
            f"{r['saturated']:>5}{r['clipped']:>6}{r['duration_s']:>7.2f}"
        )
    lines.append(f"(torque limits {limits[0]:g} / {limits[1]:g} N m; tracking over clean demos)")
    return "\n".join(lines)


def worst_clean(rows: list[EpisodeStats]) -> EpisodeStats:
    """The clean episode with the largest RMS tracking error."""
    return max((r for r in rows if r.tag == "clean"), key=lambda r: r.rms_error)
