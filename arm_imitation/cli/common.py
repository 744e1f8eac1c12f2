"""What every command does around its work: parse, run, turn failures into one line and an exit code.

Exit codes: 0 done; 2 bad input or configuration (any :class:`~arm_imitation.errors.ArmImitationError`
not listed as a failure); 1 a failure of the work itself (the command's ``failures``) or of the file
system (OSError); 130 interrupted (Ctrl-C outside the parts that handle it themselves: the
command's own writes are atomic, so an interruption leaves no half-written file).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable

from arm_imitation.cli import _interrupted_at_start
from arm_imitation.errors import ArmImitationError

EXIT_INTERRUPTED = 130


def run_command(
    parser: argparse.ArgumentParser,
    argv: list[str] | None,
    body: Callable[[argparse.Namespace], int],
    failures: tuple[tuple[type[BaseException] | tuple[type[BaseException], ...], str], ...] = (),
) -> int:
    """Parse ``argv`` with ``parser`` and return ``body(args)``; ``failures``: (exception type, what
    failed) pairs reported with exit code 1, checked before the generic bad-input case."""
    if signal.getsignal(signal.SIGINT) is _interrupted_at_start:  # start-up is over: Ctrl-C raises again
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help or a usage error (argparse lists the valid choices)
        return int(exc.code or 0)
    prog = parser.prog
    failing = tuple(x for t, _ in failures for x in (t if isinstance(t, tuple) else (t,)))
    try:
        return body(args)
    except failing as exc:
        what = next(w for t, w in failures if isinstance(exc, t))
        print(f"{prog}: {what}: {exc}", file=sys.stderr)
        return 1
    except ArmImitationError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{prog}: cannot read/write: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return _interrupted(prog)
    except ImportError as exc:  # Ctrl-C inside a C extension's initialisation surfaces as its ImportError
        if not _caused_by_interrupt(exc):
            raise
        return _interrupted(prog)


def _interrupted(prog: str) -> int:
    print(f"{prog}: interrupted (every file is written atomically: none is left half-written)", file=sys.stderr)
    return EXIT_INTERRUPTED


def _caused_by_interrupt(exc: BaseException | None) -> bool:
    """True when a KeyboardInterrupt is somewhere in ``exc``'s chain of causes and contexts."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False
