"""M1 (SKEL) and the LKIS / SOC baselines on the LASA leave-one-out protocol.

Entry point of :mod:`arm_imitation.paper.m1.benchmark` (``--help`` lists the options).
"""

import sys

from arm_imitation.paper.m1.benchmark import main

if __name__ == "__main__":
    sys.exit(main())
