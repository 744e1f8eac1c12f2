"""The three commands of the pipeline (the top layer: nothing in the package imports it).

``record-demos`` (:mod:`.record_demos`), ``train-policy`` (:mod:`.train_policy`) and
``rollout-policy`` (:mod:`.rollout_policy`); each module parses its options and calls the library.

When a command starts (its console script, or ``python -m arm_imitation.cli.<command>``), Ctrl-C
during the imports before its ``main`` runs ends the process quietly with exit code 130 instead of
a traceback (nothing has been written yet); :func:`arm_imitation.cli.common.run_command` then
restores Python's own handler, under which the command handles Ctrl-C itself.
"""

import os
import signal
import sys

COMMANDS = ("record-demos", "train-policy", "rollout-policy")


def _interrupted_at_start(signum, frame) -> None:
    sys.stderr.write("interrupted while starting; nothing was written\n")
    os._exit(130)


def _starting_a_command() -> bool:
    arg0 = sys.argv[0] if sys.argv else ""
    return arg0 == "-m" or os.path.basename(arg0) in COMMANDS


if _starting_a_command() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
    signal.signal(signal.SIGINT, _interrupted_at_start)
