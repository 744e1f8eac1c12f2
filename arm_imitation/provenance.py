"""What a cached result was computed with: the package version and a digest of its source code.

Caches (the sweep store's job keys, the reuse of a finished training) key on both, so a result is
never reused across a change to the code, committed or not, while ``__version__`` stays the same.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

from arm_imitation import __version__


@lru_cache(maxsize=1)
def source_digest() -> str:
    """Hex SHA-256 over the package's Python files (each one's path relative to the package and its
    bytes, in sorted path order); computed once per process."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()


def code_identity() -> dict[str, str]:
    """{"version", "source"}: the package version and :func:`source_digest`."""
    return {"version": __version__, "source": source_digest()}
