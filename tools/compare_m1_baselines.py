"""Fig. 4(a,b): paired comparison of SKEL, LKIS and SOC benchmark runs.

Entry point of :mod:`arm_imitation.paper.m1.compare` (``--help`` lists the options).
"""

import sys

from arm_imitation.paper.m1.compare import main

if __name__ == "__main__":
    sys.exit(main())
