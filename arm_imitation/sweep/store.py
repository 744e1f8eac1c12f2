"""Where a sweep's results live: one JSON file per finished job, keyed by what the job depends on.

A job's key is the SHA-256 of its full configuration, the hash of its input data and the package
version (:func:`job_key`), so a re-run skips every job whose key has a successful record, reruns a
job whose configuration, data or code version changed (its key changed) and retries a failed one.
Records are written atomically as jobs finish; :func:`write_table` turns them into one columnar
file (Parquet, read by pandas / pyarrow), also written atomically, so a killed sweep still leaves
a valid partial table.
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any

from arm_imitation.atomic import atomic_write_bytes, atomic_write_json
from arm_imitation.provenance import code_identity
from arm_imitation.sweep.runner import Outcome


def job_key(config: Any, data: str = "") -> str:
    """Hex SHA-256 of the canonical JSON of ``config`` (JSON-ready), the data hash and the code
    (:func:`arm_imitation.provenance.code_identity`: the package version and its source's digest)."""
    text = json.dumps({"config": config, "data": data, **code_identity()}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


class Store:
    """Job records under ``root/<key>.json``: {"key", "label", "status": "ok" | "failed", "value",
    "error", "attempts", "seconds", "node"}."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, key: str) -> Path:
        if not (len(key) == 64 and all(c in "0123456789abcdef" for c in key)):
            raise ValueError(f"a job key is 64 hex digits, got {key!r}")
        return self.root / f"{key}.json"

    def get(self, key: str) -> dict | None:
        """The record of ``key``, or None if there is none (or it cannot be read)."""
        try:
            return json.loads(self.path(key).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None

    def finished(self, key: str) -> dict | None:
        """The record of ``key`` if that job succeeded."""
        rec = self.get(key)
        return rec if rec is not None and rec.get("status") == "ok" else None

    def put(self, outcome: Outcome) -> dict:
        """Store an outcome (atomically) and return its record."""
        rec = {
            "key": outcome.task.key,
            "label": outcome.task.label,
            "status": "ok" if outcome.ok else "failed",
            "value": outcome.value,
            "error": outcome.error,
            "attempts": outcome.attempts,
            "seconds": outcome.seconds,
            "node": outcome.node,
        }
        atomic_write_json(self.path(outcome.task.key), rec)
        return rec


def flatten(record: dict, prefix: str = "") -> dict:
    """Nested dicts as one level with dotted column names; lists become JSON text."""
    out = {}
    for k, v in record.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, f"{name}."))
        elif isinstance(v, list):
            out[name] = json.dumps(v)
        else:
            out[name] = v
    return out


def write_table(path: str | Path, rows: list[dict]) -> Path:
    """One Parquet file with a row per record (flattened), written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    flat = [flatten(r) for r in rows]
    columns = list(dict.fromkeys(k for r in flat for k in r))
    table = pa.table({c: [r.get(c) for r in flat] for c in columns}) if flat else pa.table({})
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return atomic_write_bytes(path, buf.getvalue())


def run_resumable(tasks, cfg, store: Store, on_record=None) -> tuple[list[dict], int]:
    """Run the tasks of ``tasks`` that have no successful record in ``store``; store each outcome as it
    finishes and call ``on_record(records so far)``. Returns (one record per task, in task order;
    the number of tasks skipped as already finished)."""
    from arm_imitation.sweep.runner import run

    records = {t.key: store.finished(t.key) for t in tasks}
    todo = [t for t in tasks if records[t.key] is None]

    def done(outcome: Outcome) -> None:
        records[outcome.task.key] = store.put(outcome)
        if on_record is not None:
            on_record([r for r in records.values() if r is not None])

    run(todo, cfg, done)
    return [records[t.key] for t in tasks], len(tasks) - len(todo)
