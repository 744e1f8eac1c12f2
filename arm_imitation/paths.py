"""Names and paths before they touch the file system: safe slugs, length limits, containment, writability.

Every name that comes from data (a demo's ``shape``, a config's ``plant.shape``) or from the command
line (``--out``, ``--shape``, a study's method spec) goes through one of these checks first:

* :func:`check_slug` — a run or folder name: 1..128 characters of ``[A-Za-z0-9._=+-]``, starting
  with a letter or digit, never ``..``;
* :func:`check_path` — a path the user chose: no NUL byte, every component at most
  :data:`MAX_COMPONENT` bytes and the whole at most :data:`MAX_PATH` bytes (the Linux limits);
* :func:`inside` — a path built from a name stays under its root once resolved (symlinks included);
* :func:`check_output_dir` — an output folder is not a file and its nearest existing folder accepts
  a new file (probed by creating and removing one, so read-only mounts and immutable folders are
  caught as well as permissions).

Each raises :class:`~arm_imitation.errors.UnsafePathError` or
:class:`~arm_imitation.errors.OutputError` naming the option and the rule.
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

from arm_imitation.errors import OutputError, UnsafePathError

MAX_COMPONENT = 255
"""Bytes in one path component (NAME_MAX)."""
MAX_PATH = 4096
"""Bytes in a whole path (PATH_MAX)."""
MAX_SLUG = 128
"""Characters in a slug."""

_SLUG = re.compile(r"[A-Za-z0-9][A-Za-z0-9._=+-]*")


def _show(text: object, limit: int = 80) -> str:
    """repr of ``text``, cut to ``limit`` characters (a hostile name must not flood the message)."""
    r = repr(text)
    return r if len(r) <= limit else f"{r[:limit]}... ({len(str(text))} characters)"


def check_slug(name: object, what: str = "name") -> str:
    """``name`` if it is a safe single path component (see the module docstring), else UnsafePathError."""
    if not isinstance(name, str) or not 0 < len(name) <= MAX_SLUG or not _SLUG.fullmatch(name) or ".." in name:
        raise UnsafePathError(
            f"{what} {_show(name)} is not a safe name: use 1..{MAX_SLUG} characters of letters, digits "
            "and . _ = + - (starting with a letter or digit, no '..')"
        )
    return name


def check_path(path: str | os.PathLike, what: str = "path") -> Path:
    """``Path(path)`` if it has no NUL byte and fits the length limits, else UnsafePathError."""
    text = os.fspath(path)
    if "\0" in text:
        raise UnsafePathError(f"{what} {_show(text)} contains a NUL byte")
    try:
        raw = os.fsencode(text)
    except UnicodeEncodeError as exc:
        raise UnsafePathError(f"{what} {_show(text)} cannot be encoded for the file system: {exc}") from None
    if len(raw) > MAX_PATH:
        raise UnsafePathError(f"{what} is {len(raw)} bytes long; the limit is {MAX_PATH}: {_show(text)}")
    long = [p for p in raw.split(b"/") if len(p) > MAX_COMPONENT]
    if long:
        raise UnsafePathError(
            f"{what} has a component of {len(long[0])} bytes; the limit is {MAX_COMPONENT}: {_show(text)}"
        )
    return Path(text)


def inside(root: str | os.PathLike, path: str | os.PathLike, what: str = "path") -> Path:
    """``path`` if, resolved, it lies under resolved ``root`` (else UnsafePathError)."""
    root_r, path_r = Path(root).resolve(), Path(path).resolve()
    if path_r != root_r and root_r not in path_r.parents:
        raise UnsafePathError(f"{what} {_show(str(path))} resolves to {path_r}, outside {root_r}")
    return Path(path)


def probe_writable(folder: Path) -> None:
    """Create and remove one temp file in ``folder`` (OutputError if that fails)."""
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=".write-probe.")
    except OSError as exc:
        raise OutputError(f"{folder} is not writable: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(name)


def nearest_existing(path: Path) -> Path:
    """``path`` or its closest ancestor that exists."""
    path = Path(os.path.abspath(path))
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def check_output_dir(path: str | os.PathLike, what: str = "--out") -> Path:
    """An output folder that can be created or written: not a file, within the length limits, and its
    nearest existing folder writable (probed). Creates nothing that stays."""
    path = check_path(path, what)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what} {path} is a file, not a folder; choose a folder")
    base = nearest_existing(path)
    if not base.is_dir():
        raise OutputError(f"{what} {path}: {base} is a file, not a folder")
    probe_writable(base)
    return path


def check_replaceable_json(path: str | os.PathLike, keys: tuple[str, ...], what: str) -> Path:
    """``path`` if it is absent or holds a JSON object with every one of ``keys`` (a file this package
    wrote earlier, so replacing it loses nothing of anyone else's); else OutputError."""
    import json

    path = check_path(path, what)
    if not path.exists() and not path.is_symlink():
        return path
    try:
        obj = json.loads(path.read_bytes()) if path.is_file() else None
    except (OSError, ValueError, RecursionError):
        obj = None
    if not (isinstance(obj, dict) and all(k in obj for k in keys)):
        raise OutputError(
            f"{what} {path} exists and is not a file this command wrote (a JSON object with {list(keys)}); "
            "it is left as it is: choose another path"
        )
    return path
