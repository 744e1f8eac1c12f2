"""Fig. 3: SKEL vs LKIS rollouts from perturbed starts.

Entry point of :mod:`arm_imitation.paper.m1.fig3` (``--help`` lists the options).
"""

import sys

from arm_imitation.paper.m1.fig3 import main

if __name__ == "__main__":
    sys.exit(main())
