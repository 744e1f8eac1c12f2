"""Console entry points. Each verb's argument parsing and logic live in its own module."""

from __future__ import annotations

import sys


def record_demos_main(argv: list[str] | None = None) -> int:
    """`record-demos`: record expert demonstrations as MCAP files."""
    from arm_imitation import record

    return record.main(argv)


def _not_implemented(verb: str) -> int:
    print(f"{verb}: not implemented yet in this version of arm_imitation.", file=sys.stderr)
    return 2


def train_policy_main(argv: list[str] | None = None) -> int:
    """`train-policy`: fit M2 / BC from recorded demonstrations."""
    return _not_implemented("train-policy")


def rollout_policy_main(argv: list[str] | None = None) -> int:
    """`rollout-policy`: closed-loop MuJoCo rollouts of a trained policy."""
    from arm_imitation import rollout_cli

    return rollout_cli.main(argv)
