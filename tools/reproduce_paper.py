"""Run every figure step of the paper's reproduction and write REPORT.md.

Entry point of :mod:`arm_imitation.paper.reproduce.cli` (``--help`` lists the options).
"""

import sys

from arm_imitation.paper.reproduce.cli import main

if __name__ == "__main__":
    sys.exit(main())
