"""Closed-loop study on the arm (shapes x variants x methods x seeds x folds): tables, Fig. 4(c), Fig. 5.

Entry point of :mod:`arm_imitation.paper.closed_loop.run` (``--help`` lists the options).
"""

import sys

from arm_imitation.paper.closed_loop.run import main

if __name__ == "__main__":
    sys.exit(main())
