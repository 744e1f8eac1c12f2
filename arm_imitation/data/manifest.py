"""The recording manifest of one shape folder: what a recording wrote, and whether it completed.

``<out>/<Shape>/.recording.json`` = ``{"status": "recording" | "complete", "files": {name: sha256},
"writing": [names], "format": 1}``. A recording calls :func:`begin` before it writes anything
(status "recording", so a folder left by a killed recording is recognisable) and :func:`finish`
when every file is written (status "complete", the SHA-256 of each file).

Ownership: a file belongs to the recordings of a folder when the manifest lists it with its current
SHA-256, or when it has no manifest entry but is a readable demo of this package whose metadata
names the shape, demo and episode of its file name (a folder recorded before manifests existed:
such files of the demos being recorded are adopted). Only owned files are overwritten or removed as
stale; any other file in the way stops the recording before it starts
(:class:`~arm_imitation.errors.OutputError`), and any other file is never removed.

:func:`check_folder` is what training asks: no manifest is accepted (demos written by other means),
an incomplete recording or a demo file the manifest does not vouch for is refused
(:class:`~arm_imitation.errors.DatasetError`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from arm_imitation.atomic import atomic_write_json
from arm_imitation.errors import ArmImitationError, DatasetError, OutputError

MANIFEST = ".recording.json"
FORMAT = 1


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read(folder: Path) -> dict | None:
    """The manifest of ``folder`` (None when there is none; DatasetError when it is unreadable)."""
    path = Path(folder) / MANIFEST
    if not path.exists():
        return None
    try:
        obj = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError) as exc:
        raise DatasetError(f"{path} is not a readable recording manifest: {exc}") from None
    ok = isinstance(obj, dict) and isinstance(obj.get("files"), dict) and obj.get("status") in ("recording", "complete")
    if not ok or not all(isinstance(k, str) and isinstance(v, str) for k, v in obj["files"].items()):
        raise DatasetError(f"{path} is not a recording manifest (needs status and files)")
    return obj


def _legacy_owned(path: Path, shape: str) -> bool:
    """A readable demo of this package whose metadata names the shape, demo and episode of its file name."""
    from arm_imitation.data.reader import read_demo
    from arm_imitation.data.recorder import parse_episode_file

    parsed = parse_episode_file(path.name)
    if parsed is None:
        return False
    try:
        meta = read_demo(path).metadata
    except ArmImitationError:
        return False
    return (meta.get("shape"), meta.get("demo_index"), meta.get("episode")) == (shape, *parsed)


def owned(folder: Path, manifest: dict | None) -> dict[str, str]:
    """{name: sha256} of the manifest's files still on disk unchanged."""
    files = (manifest or {}).get("files", {})
    return {n: h for n, h in files.items() if (Path(folder) / n).is_file() and sha256_file(Path(folder) / n) == h}


def begin(folder: Path, shape: str, planned: list[str], demos: list[int]) -> None:
    """Before recording the files ``planned`` (names) of ``demos`` into ``folder``: adopt the files of
    those demos recorded before manifests existed, refuse any other file in the way, then mark the
    folder as being recorded."""
    folder = Path(folder)
    mine = owned(folder, read(folder))
    if folder.is_dir():
        for path in sorted(folder.glob("demo_*.mcap")):
            if path.name not in mine and _demo_index(path.name) in demos and _legacy_owned(path, shape):
                mine[path.name] = sha256_file(path)
    blocked = [name for name in planned if (folder / name).exists() and name not in mine]
    if blocked:
        raise OutputError(
            f"{folder} holds files this recording would replace but did not write: {blocked[:5]}; "
            "move them away or record into another --out"
        )
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(folder / MANIFEST, {"format": FORMAT, "status": "recording", "files": mine, "writing": planned})


def finish(folder: Path, written: list[str], demos: list[int]) -> list[Path]:
    """Mark ``folder`` complete with the ``written`` file names; remove as stale the owned files of
    ``demos`` that this recording did not write. Returns the removed paths."""
    folder = Path(folder)
    mine = owned(folder, read(folder))
    keep = set(written)
    stale = [folder / n for n in sorted(mine) if n not in keep and _demo_index(n) in demos]
    for path in stale:
        path.unlink()
        mine.pop(path.name)
    mine.update({n: sha256_file(folder / n) for n in written})
    atomic_write_json(folder / MANIFEST, {"format": FORMAT, "status": "complete", "files": dict(sorted(mine.items()))})
    return stale


def _demo_index(name: str) -> int | None:
    from arm_imitation.data.recorder import parse_episode_file

    parsed = parse_episode_file(name)
    return None if parsed is None else parsed[0]


def check_folder(folder: Path, files: list[dict]) -> None:
    """DatasetError when ``folder``'s manifest says the recording did not complete, or a demo file
    (``files``: rows {name, sha256}) is not the one the recording wrote."""
    manifest = read(folder)
    if manifest is None:
        return
    if manifest["status"] != "complete":
        raise DatasetError(
            f"the recording into {folder} did not complete (interrupted or killed); "
            "run record-demos again for this shape before training"
        )
    listed = manifest["files"]
    foreign = [f["name"] for f in files if listed.get(f["name"]) != f["sha256"]]
    if foreign:
        raise DatasetError(
            f"{folder}: {foreign[:5]} were not written by the recording its {MANIFEST} describes "
            "(added or changed afterwards); remove them or record again"
        )
