"""arm_imitation: provably stabilizing Koopman imitation policies for a MuJoCo two-link arm."""

__version__ = "0.1.0"
