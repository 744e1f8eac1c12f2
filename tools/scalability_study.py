"""Fig. 6: time to convergence vs n, ours vs LMI-constrained PGD.

Entry point of :mod:`arm_imitation.paper.scalability_study` (``--help`` lists the options).
"""

import sys

from arm_imitation.paper.scalability_study import main

if __name__ == "__main__":
    sys.exit(main())
