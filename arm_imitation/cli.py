"""Console entry points. Each verb's argument parsing and logic live in its own module."""

from __future__ import annotations


def record_demos_main(argv: list[str] | None = None) -> int:
    """`record-demos`: record expert demonstrations as MCAP files."""
    from arm_imitation import record

    return record.main(argv)


def train_policy_main(argv: list[str] | None = None) -> int:
    """`train-policy`: fit M2 / BC from recorded demonstrations."""
    from arm_imitation import train

    return train.main(argv)


def rollout_policy_main(argv: list[str] | None = None) -> int:
    """`rollout-policy`: closed-loop MuJoCo rollouts of a trained policy."""
    from arm_imitation import rollout_cli

    return rollout_cli.main(argv)
