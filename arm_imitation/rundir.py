"""A training run directory committed as a whole, under an exclusive lock.

``with RunCommit(out, mode) as commit:`` checks ``out`` and takes an exclusive advisory lock
(``flock``) on it before any work; the run's files are then written into ``commit.stage()``, a
temporary sibling folder ``.<name>.staging-*``, and on a clean exit the stage is renamed into place
in one step. A reader therefore sees the previous run or the new one, never a mix; an exception
(or Ctrl-C) leaves ``out`` exactly as it was and removes the stage. A second process that asks for
the same ``out`` while the lock is held fails at once with :class:`~arm_imitation.errors.OutputError`.

``mode``: ``"new"`` (``out`` absent or an empty folder), ``"resume"`` or ``"overwrite"`` (``out``
holds a run). A folder that holds files but no run is always refused: nothing here replaces files it
did not write. When a run is replaced, every entry of the old folder that is not a run file
(:data:`RUN_FILES`, e.g. an ``eval/`` folder a study wrote beside the run) is moved into the new one,
so nothing is lost; the old run files are then removed.

The lock is on the folder itself (created empty if needed), so no lock file is left behind. The
replacement uses ``renameat2(RENAME_EXCHANGE)`` where the kernel offers it (one atomic swap), else
two renames (a moment where ``out`` is absent, never a mixed run). The stage exists only while the
finished run is written, so a process killed outright (kill -9) at that moment can leave a hidden
``.<name>.staging-*`` sibling behind, never a half-written ``out``.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import tempfile
from pathlib import Path

from arm_imitation.atomic import folder_mode
from arm_imitation.errors import ConfigError, OutputError
from arm_imitation.paths import MAX_COMPONENT, check_output_dir, probe_writable

RUN_FILES = (
    "settings.json",
    "loss.png",
    "policy.safetensors",
    "config.json",
    "metrics.json",
    "certificate.json",
    "resume.safetensors",
    "resume.json",
)
"""The files train-policy writes into a run directory."""
RUN_MARKERS = ("config.json", "resume.json")
"""A folder holding one of these is a run."""
MODES = ("new", "resume", "overwrite")


def is_run(folder: Path) -> bool:
    """True when ``folder`` holds a train-policy run (a config.json or resume.json)."""
    return any((Path(folder) / name).is_file() for name in RUN_MARKERS)


def _exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` atomically with renameat2(RENAME_EXCHANGE); False where unsupported."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(a))


class RunCommit:
    """See the module docstring. Attributes: ``out`` (target folder), ``mode``."""

    def __init__(self, out: str | os.PathLike, mode: str = "new") -> None:
        if mode not in MODES:
            raise ConfigError(f"unknown run directory mode {mode!r}; valid: {list(MODES)}")
        self.out = Path(os.path.abspath(check_output_dir(out)))
        if not self.out.name or len(os.fsencode(self.out.name)) > MAX_COMPONENT - 32:
            raise OutputError(f"--out {self.out}: the run folder needs a name of 1..{MAX_COMPONENT - 32} bytes")
        self.mode = mode
        self._fd: int | None = None
        self._created = False
        self._stage: Path | None = None

    def __enter__(self) -> RunCommit:
        out = self.out
        if not out.exists():
            out.mkdir(parents=True)
            self._created = True
        self._fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._release()
            raise OutputError(
                f"{out} is being written by another process (its lock is held); wait for it or choose another --out"
            ) from None
        try:
            self._check_contents()
            probe_writable(out)
            probe_writable(out.parent)
        except BaseException:
            self._release()
            raise
        return self

    def _check_contents(self) -> None:
        entries = sorted(p.name for p in self.out.iterdir())
        run = is_run(self.out)
        if entries and not run:
            shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
            raise OutputError(
                f"{self.out} is not empty and holds no train-policy run (found {shown}); "
                "choose a new or empty folder: nothing here replaces files it did not write"
            )
        if self.mode == "resume" and not (self.out / "resume.json").is_file():
            raise ConfigError(f"--resume: no resumable run in {self.out} (missing resume.json)")
        if run and self.mode == "new":
            raise ConfigError(
                f"{self.out} already holds a run; pass --resume to continue it or --overwrite to replace it"
            )

    def stage(self) -> Path:
        """The temporary sibling folder the run's files go into (created on first use)."""
        if self._stage is None:
            self._stage = Path(tempfile.mkdtemp(dir=self.out.parent, prefix=f".{self.out.name}.staging-"))
            os.chmod(self._stage, folder_mode())  # mkdtemp makes 0700; give the usual permissions
        return self._stage

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None and self._stage is not None:
                self._commit()
        finally:
            if self._stage is not None and self._stage.exists():
                _remove_run_folder(self._stage)
            if exc_type is not None and self._created:
                _rmdir_if_empty(self.out)
            self._release()

    def _commit(self) -> None:
        stage, out = self._stage, self.out
        if not any(out.iterdir()):
            os.rename(stage, out)  # replaces the empty (locked) folder in one step
            self._stage = None
            return
        holder = None
        if _exchange(stage, out):
            old = stage  # the swap left the previous run at the stage's name
        else:
            holder = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
            old = holder / "run"
            os.rename(out, old)
            os.rename(stage, out)
        self._stage = None
        for entry in old.iterdir():  # carry everything that is not a run file into the new run
            if entry.name not in RUN_FILES:
                os.rename(entry, out / entry.name)
        _remove_run_folder(old)
        if holder is not None:
            _rmdir_if_empty(holder)

    def _release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None


def _remove_run_folder(folder: Path) -> None:
    """Delete the run files in ``folder`` and the folder if that leaves it empty (nothing else)."""
    for name in RUN_FILES:
        (folder / name).unlink(missing_ok=True)
    for tmp in folder.glob(".*.tmp"):  # atomic_write's own temp files
        tmp.unlink(missing_ok=True)
    _rmdir_if_empty(folder)


def _rmdir_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass
