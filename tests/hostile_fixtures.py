"""Hostile variants of the tiny real recording: copies of its MCAP files, some rewritten through the
project's own writer (so every CRC and digest is valid) with edited metadata or values."""

from __future__ import annotations

import shutil
from pathlib import Path

from train_fixtures import SHAPE, tiny_demos

from arm_imitation.data.demo import ARRAY_FIELDS, DemoRecord
from arm_imitation.data.writer import read_demo, write_demo


def demo_copy(dst: Path, files: tuple[str, ...] | None = None) -> Path:
    """``dst/<SHAPE>`` holding copies of the tiny demos (``files``: only these names)."""
    src = tiny_demos() / SHAPE
    folder = Path(dst) / SHAPE
    folder.mkdir(parents=True, exist_ok=True)
    for path in sorted(src.glob("demo_*.mcap")):
        if files is None or path.name in files:
            shutil.copy(path, folder / path.name)
    return folder


def rewrite(path: Path, target: Path | None = None, meta: dict | None = None, **values) -> Path:
    """Re-write the demo at ``path`` (to ``target``) with metadata keys ``meta`` replaced and array
    entries set: ``values`` maps a field to ((step, joint), value) pairs, e.g. q=[((10, 0), 1e6)]."""
    rec = read_demo(path)
    arrays = {f: getattr(rec, f).copy() for f in ARRAY_FIELDS}
    for field, entries in values.items():
        for index, value in entries:
            arrays[field][index] = value
    out = DemoRecord(dict(rec.metadata, **(meta or {})), rec.t, **arrays, mjcf_xml=rec.mjcf_xml)
    return write_demo(target or path, out)


def clean_demos(dst: Path) -> Path:
    """``dst/<SHAPE>`` with the three clean demos only (the smallest trainable folder)."""
    return demo_copy(dst, ("demo_0.mcap", "demo_1.mcap", "demo_2.mcap"))
