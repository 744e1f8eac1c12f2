"""Train M2-coupling, M2-linear and BC over shapes and arm variants; print a table.

Entry point of :mod:`arm_imitation.paper.train_matrix` (``--help`` lists the options).
"""

import sys

from arm_imitation.paper.train_matrix import main

if __name__ == "__main__":
    sys.exit(main())
