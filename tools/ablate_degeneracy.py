"""Ablation of the coupling layer's scale degeneracy.

Entry point of :mod:`arm_imitation.paper.ablate_degeneracy` (``--help`` lists the options).
"""

import sys

from arm_imitation.paper.ablate_degeneracy import main

if __name__ == "__main__":
    sys.exit(main())
